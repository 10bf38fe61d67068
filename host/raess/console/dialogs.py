"""Modal dialogs: confirm a stop clear, pick from a list, a parameter form, a path input."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Input, Label, OptionList, Select
from textual.widgets.option_list import Option

from raess.console.params import ParamChoice, ParamError, validate

DIALOG_CSS = """
ModalScreen { align: center middle; background: $background 60%; }
ModalScreen > Vertical { width: 90; height: auto; max-height: 40; border: thick $warning;
                         background: $surface; padding: 1 2; }
ModalScreen Label { width: 1fr; margin-bottom: 1; }
ModalScreen .title { text-style: bold; }
ModalScreen .error { color: $error; text-style: bold; }
ModalScreen Horizontal { height: auto; align: right middle; }
ModalScreen Button { margin-left: 2; }
ModalScreen OptionList { height: auto; max-height: 20; }
"""


class ConfirmClearStop(ModalScreen[bool]):
    """Ask before sending ``clear_stop``; names the latched reason. Cancel has the focus (Enter cancels)."""

    DEFAULT_CSS = DIALOG_CSS
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "confirm", "Clear stop"),
        Binding("n,escape", "cancel", "Cancel"),
    ]

    def __init__(self, reason: str) -> None:
        super().__init__()
        self.reason = reason
        self.question = (
            f"Clear the latched stop “{reason or 'no reason reported'}”?\n"
            "The firmware refuses while the cause persists (force above ε_L, robot in a stop)."
        )

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label("CLEAR STOP", classes="title")
            yield Label(self.question, id="question")
            with Horizontal():
                yield Button("Clear stop (y)", variant="error", id="confirm")
                yield Button("Cancel (n)", variant="primary", id="cancel")

    def on_mount(self) -> None:
        self.query_one("#cancel", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "confirm")

    def action_confirm(self) -> None:
        self.dismiss(True)

    def action_cancel(self) -> None:
        self.dismiss(False)


class ChooseScreen(ModalScreen[str | None]):
    """Pick one of ``options`` ((id, label) pairs); Enter selects, Escape cancels."""

    DEFAULT_CSS = DIALOG_CSS
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]

    def __init__(self, title: str, options: Sequence[tuple[str, str]], current: str | None = None) -> None:
        super().__init__()
        self.title_text = title
        self.options = list(options)
        self.current = current

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label(self.title_text, classes="title")
            yield OptionList(*(Option(label, id=oid) for oid, label in self.options), id="choices")

    def on_mount(self) -> None:
        ol = self.query_one(OptionList)
        ids = [oid for oid, _ in self.options]
        if self.current in ids:
            ol.highlighted = ids.index(self.current)
        ol.focus()

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(event.option.id)

    def action_cancel(self) -> None:
        self.dismiss(None)


class ParamScreen(ModalScreen[tuple[str, float] | None]):
    """Name + value of a firmware parameter, validated against the configuration's range before sending."""

    DEFAULT_CSS = DIALOG_CSS
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]

    def __init__(self, choices: Sequence[ParamChoice], initial: str | None = None) -> None:
        super().__init__()
        self.choices = list(choices)
        self.initial = initial if initial in {c.name for c in choices} else self.choices[0].name
        self.error = ""

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label("CHANGE A FIRMWARE THRESHOLD (sent as an authenticated ConfigCmd)", classes="title")
            yield Select([(c.name, c.name) for c in self.choices], value=self.initial, allow_blank=False, id="name")
            yield Label(self._describe(self.initial), id="range")
            yield Input(placeholder="value (Enter to send)", id="value")
            yield Label("", id="error", classes="error")
            with Horizontal():
                yield Button("Send", variant="warning", id="send")
                yield Button("Cancel", id="cancel")

    def _describe(self, name: Any) -> str:
        return next((c.describe() for c in self.choices if c.name == name), "")

    def on_mount(self) -> None:
        self.query_one("#value", Input).focus()

    def on_select_changed(self, event: Select.Changed) -> None:
        self.query_one("#range", Label).update(self._describe(event.value))

    def submit(self) -> None:
        name = self.query_one("#name", Select).value
        text = self.query_one("#value", Input).value
        try:
            result = validate(self.choices, str(name), text)
        except ParamError as exc:
            self.error = str(exc)
            self.query_one("#error", Label).update(self.error)
            return
        self.dismiss(result)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        self.submit()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "send":
            self.submit()
        else:
            self.dismiss(None)

    def action_cancel(self) -> None:
        self.dismiss(None)


class PathScreen(ModalScreen[str | None]):
    """A planned-path file; must exist on this machine (the host shares it: the socket is local)."""

    DEFAULT_CSS = DIALOG_CSS
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Label("LOAD A PLANNED PATH", classes="title")
            yield Input(placeholder="path to the planned path file (Enter to send)", id="file")
            yield Label("", id="error", classes="error")

    def on_mount(self) -> None:
        self.query_one(Input).focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        path = Path(event.value.strip()).expanduser()
        if not event.value.strip() or not path.is_file():
            self.query_one("#error", Label).update(f"no such file: {event.value.strip()!r}")
            return
        self.dismiss(str(path.resolve()))

    def action_cancel(self) -> None:
        self.dismiss(None)
