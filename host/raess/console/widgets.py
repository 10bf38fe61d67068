"""The console's widgets: the safety banner, status panels and the event log."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rich.text import Text
from textual.widgets import RichLog, Static

from raess.console.view import BANNER_CLASSES, Banner, Status


class SafetyBanner(Static):
    """The mode, full width, in the mode's colour: unmissable."""

    DEFAULT_CSS = """
    SafetyBanner { height: 3; width: 1fr; content-align: center middle; text-style: bold; }
    SafetyBanner.-follow { background: #1a7f37; color: white; }
    SafetyBanner.-hold { background: #f0a000; color: black; }
    SafetyBanner.-stopped { background: #c00000; color: white; }
    SafetyBanner.-cleaning { background: #1f5fbf; color: white; }
    SafetyBanner.-lost { background: #8b008b; color: white; }
    SafetyBanner.-unknown { background: #f0a000; color: black; }
    """

    def __init__(self, **kw: Any) -> None:
        super().__init__(**kw)
        self.banner = Banner("", "-lost")

    def show(self, banner: Banner) -> None:
        if banner == self.banner and self.has_class(banner.css_class):
            return
        self.banner = banner
        self.remove_class(*BANNER_CLASSES)
        self.add_class(banner.css_class)
        self.update(banner.text)


class ReplyLine(Static):
    """The last command and the host's (or the console's own) answer to it."""

    DEFAULT_CSS = """
    ReplyLine { height: 1; width: 1fr; padding: 0 1; }
    ReplyLine.-ok { color: $success; }
    ReplyLine.-refused { color: white; background: #c00000; text-style: bold; }
    """

    def __init__(self, **kw: Any) -> None:
        super().__init__("no command sent yet", **kw)
        self.text = ""

    def show(self, text: str, ok: bool) -> None:
        self.text = text
        self.set_class(ok, "-ok")
        self.set_class(not ok, "-refused")
        self.update(text)


class Panel(Static):
    """A bordered panel whose content is ``render_status(status)``."""

    DEFAULT_CSS = """
    Panel { border: round $primary; height: auto; width: 1fr; padding: 0 1; }
    Panel.-stale { color: $text-muted; border: round $error; }
    """

    def __init__(self, title: str, render_status: Callable[[Status], Text], **kw: Any) -> None:
        super().__init__("waiting for status", **kw)
        self.border_title = title
        self.render_status = render_status
        self.text = Text()

    def show(self, status: Status) -> None:
        text = self.render_status(status)
        text.rstrip()
        if text == self.text:
            return  # unchanged: no refresh, no re-layout
        self.text = text
        self.update(text)


class EventLog(RichLog):
    """Host events (deduplicated across statuses) and the console's own actions and replies, newest last."""

    DEFAULT_CSS = """
    EventLog { border: round $secondary; height: 1fr; }
    """

    def __init__(self, max_seen: int = 5000, **kw: Any) -> None:
        super().__init__(wrap=True, markup=False, max_lines=2000, **kw)
        self.border_title = "events"
        self.entries: list[str] = []
        self._seen: dict[tuple[Any, ...], None] = {}
        self._max_seen = max_seen

    def add(self, stamp: str, source: str, text: str, style: str = "") -> None:
        line = Text(f"{stamp} ", style="dim")
        line.append(f"{source:<10} ", style="bold")
        line.append(text, style=style)
        self.entries.append(line.plain)
        del self.entries[:-2000]
        self.write(line)

    def add_host_events(self, events: Any) -> None:
        if not isinstance(events, list):
            return
        for ev in events:
            if not isinstance(ev, dict):
                continue
            key = (ev.get("t"), ev.get("kind"), ev.get("text"))
            if key in self._seen:
                continue
            self._seen[key] = None
            if len(self._seen) > self._max_seen:
                del self._seen[next(iter(self._seen))]
            t = ev.get("t")
            stamp = f"{t:10.2f}" if isinstance(t, int | float) else " " * 10
            kind = str(ev.get("kind", "event"))
            style = "bold red" if any(w in kind.lower() for w in ("stop", "fault", "error", "lost")) else ""
            self.add(stamp, kind, str(ev.get("text", "")), style)
