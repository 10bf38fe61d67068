"""The operator console app: live status from the host, operator commands with their replies shown."""

from __future__ import annotations

import threading
import time
from typing import Any, ClassVar

from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.message import Message
from textual.widgets import Footer

from raess.config import Config, firmware_parameters, load_config
from raess.console import view
from raess.console.dialogs import ChooseScreen, ConfirmClearStop, ParamScreen, PathScreen
from raess.console.link import StatusReader, send_command, world_call
from raess.console.params import choices_from
from raess.console.widgets import EventLog, Panel, ReplyLine, SafetyBanner

LOST_AFTER_S = 1.0
# paper 1 Table 3: the nine tracking strategies
STRATEGIES = [(d, th) for d in (5.0, 10.0, 15.0) for th in (30.0, 45.0, 60.0)]


class StatusArrived(Message):
    def __init__(self, status: dict[str, Any]) -> None:
        super().__init__()
        self.status = status


class LinkChanged(Message):
    def __init__(self, up: bool, detail: str) -> None:
        super().__init__()
        self.up = up
        self.detail = detail


class CommandReplied(Message):
    def __init__(self, label: str, reply: dict[str, Any]) -> None:
        super().__init__()
        self.label = label
        self.reply = reply


class WorldStatus(Message):
    def __init__(self, reply: dict[str, Any]) -> None:
        super().__init__()
        self.reply = reply


def _now_stamp() -> str:
    return time.strftime("%H:%M:%S").rjust(10)


class ConsoleApp(App[int]):
    """The operator console; ``host_socket`` is the host's operator socket, ``world_control`` the simulated
    world's control socket (simulation only: world panel and simulated pedals)."""

    TITLE = "raess operator console"
    ENABLE_COMMAND_PALETTE = False
    CSS = """
    #row1, #row2 { height: auto; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("s", "stop", "STOP"),
        Binding("space", "stop", "STOP", show=False),
        Binding("f", "inhibit", "Inhibit/allow"),
        Binding("c", "clean", "Clean lens"),
        Binding("x", "clear_stop", "Clear stop"),
        Binding("p", "profile", "Profile"),
        Binding("t", "strategy", "Strategy"),
        Binding("e", "param", "Threshold"),
        Binding("l", "load_path", "Load path"),
        Binding("1", "pedal('left')", "Sim left pedal"),
        Binding("2", "pedal('right')", "Sim right pedal"),
        Binding("q", "quit", "Quit"),
    ]

    def __init__(self, host_socket: str, world_control: str | None = None, config: Config | None = None) -> None:
        super().__init__()
        self.host_socket = host_socket
        self.world_control = world_control
        self.cfg = config if config is not None else load_config()
        self.profiles = {t["name"]: t for t in self.cfg["tissue"]}
        self.param_choices = choices_from(firmware_parameters(self.cfg))
        fx = self.cfg["fixture"]
        self.fixture_bounds = {k: (fx[k]["k1"], fx[k]["k2"]) for k in ("position", "orientation", "axis_line")}
        self.status: dict[str, Any] | None = None
        self.last_status_at: float | None = None  # time.monotonic() of the last status
        self.started_at = time.monotonic()
        self.connected = False
        self.world: dict[str, Any] | None = None
        self.sent: list[tuple[str, dict[str, Any]]] = []  # every command the console sent, in order
        self.last_param: str | None = None
        self._inhibit_requested = False
        self._reader = StatusReader(host_socket, self._on_status_thread, self._on_link_thread)

    # ---- layout ------------------------------------------------------------------------------

    def compose(self) -> ComposeResult:
        # the main screen's widgets are kept by reference: ``self.query`` would search a dialog on top
        self.banner = SafetyBanner(id="banner")
        self.reply_line = ReplyLine(id="reply")
        self.event_log = EventLog(id="events")
        row1 = [
            Panel("robot", view.robot_text, id="robot"),
            Panel("fixtures (ratio k)", lambda s: view.fixture_text(s, self.fixture_bounds), id="fixtures"),
            Panel("tracker", view.tracker_text, id="tracker"),
            Panel("firmware", view.firmware_text, id="firmware"),
        ]
        row2 = [
            Panel("force", lambda s: view.force_text(s, self.profiles), id="force"),
            Panel("pedals / IMU", view.pedals_text, id="pedals"),
            Panel("tracking / loop", view.loop_text, id="loop"),
        ]
        row2[0].styles.width = "2fr"
        self.world_panel = Panel("world (simulation)", lambda s: view.world_text(self.world), id="world")
        if self.world_control:
            row2.append(self.world_panel)
        self.panels = {p.id or "": p for p in row1 + row2}
        yield self.banner
        yield self.reply_line
        yield Horizontal(*row1, id="row1")
        yield Horizontal(*row2, id="row2")
        yield self.event_log
        yield Footer()

    def on_mount(self) -> None:
        self.banner.show(view.banner(None, False))
        self.log_console("console", f"connecting to {self.host_socket}")
        self._reader.start()
        self.set_interval(0.1, self._watch_link)
        if self.world_control:
            self.set_interval(0.5, self._poll_world)

    def on_unmount(self) -> None:
        self._reader.stop(join_s=0.0)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action == "pedal":
            return self.world_control is not None
        return True

    # ---- status ------------------------------------------------------------------------------

    def _on_status_thread(self, status: dict[str, Any]) -> None:
        self.post_message(StatusArrived(status))

    def _on_link_thread(self, up: bool, detail: str) -> None:
        self.post_message(LinkChanged(up, detail))

    def on_status_arrived(self, msg: StatusArrived) -> None:
        self.status = msg.status
        self.last_status_at = time.monotonic()
        self.connected = True
        self.banner.show(view.banner(self.status, True))
        for panel in self.panels.values():
            panel.set_class(False, "-stale")
            if panel.id != "world":
                panel.show(self.status)
        self.event_log.add_host_events(self.status.get("events"))

    def on_link_changed(self, msg: LinkChanged) -> None:
        if msg.detail != getattr(self, "_last_link_detail", None):
            self._last_link_detail = msg.detail
            self.log_console("link", msg.detail, "" if msg.up else "bold red")

    def _watch_link(self) -> None:
        now = time.monotonic()
        silent = now - (self.last_status_at if self.last_status_at is not None else self.started_at)
        if silent <= LOST_AFTER_S and self.last_status_at is not None:
            return
        was = self.connected
        self.connected = False
        if self.last_status_at is None and silent <= LOST_AFTER_S:
            return  # just started: "waiting for host"
        self.banner.show(view.banner(self.status, False, silent))
        if was:
            self.log_console("link", f"CONNECTION LOST: no status for {LOST_AFTER_S:.0f} s", "bold red")
            for panel in self.panels.values():
                panel.set_class(True, "-stale")

    # ---- commands ----------------------------------------------------------------------------

    def log_console(self, source: str, text: str, style: str = "") -> None:
        self.event_log.add(_now_stamp(), source, text, style)

    def send(self, cmd: str, **kw: Any) -> None:
        """Send a command on its own thread; its reply is shown when it arrives."""
        self.sent.append((cmd, kw))
        label = cmd + ("" if not kw else " " + " ".join(f"{k}={v!r}" for k, v in kw.items()))
        self.log_console("operator", f"→ {label}", "bold")

        def run() -> None:
            self.post_message(CommandReplied(label, send_command(self.host_socket, cmd, **kw)))

        threading.Thread(target=run, name=f"console-{cmd}", daemon=True).start()

    def on_command_replied(self, msg: CommandReplied) -> None:
        ok = bool(msg.reply.get("ok"))
        text = f"{msg.label}: {'OK' if ok else 'REFUSED'} — {msg.reply.get('reply', '')}"
        self.reply_line.show(text, ok)
        self.log_console("reply", text, "green" if ok else "bold red")
        if not ok:
            self.notify(text, title="command refused", severity="error", timeout=8)

    def refuse_locally(self, text: str) -> None:
        self.reply_line.show(f"not sent — {text}", False)
        self.log_console("console", f"not sent — {text}", "bold red")

    def action_stop(self) -> None:
        self.send("stop")

    def action_inhibit(self) -> None:
        current = self.status.get("inhibit") if self.status else None
        if not isinstance(current, bool):
            current = self._inhibit_requested
        self._inhibit_requested = not current
        self.send("inhibit", value=not current)

    def action_clean(self) -> None:
        self.send("clean")

    def action_clear_stop(self) -> None:
        reason = view.latched_reason(self.status)

        def done(confirmed: bool | None) -> None:
            if confirmed:
                self.send("clear_stop", reason=reason)
            else:
                self.log_console("operator", "clear stop cancelled")

        self.push_screen(ConfirmClearStop(reason), done)

    def action_profile(self) -> None:
        current = view.sub(self.status, "force").get("profile")
        options = [
            (name, f"{name:<20} ε_L {t['eps_low_n']:6.2f} N   ε_H {t['eps_high_n']:6.2f} N")
            for name, t in self.profiles.items()
        ]

        def done(name: str | None) -> None:
            if name:
                self.send("profile", name=name)

        self.push_screen(ChooseScreen("SELECT THE TISSUE PROFILE", options, current), done)

    def action_strategy(self) -> None:
        s = view.sub(self.status, "strategy")
        current = f"{s.get('d_ie_mm', '')},{s.get('theta_ie_deg', '')}"
        options = [(f"{d},{th}", f"D_IE {d:4.0f} mm   θ_IE {th:3.0f}°") for d, th in STRATEGIES]

        def done(choice: str | None) -> None:
            if choice:
                d, th = (float(v) for v in choice.split(","))
                self.send("strategy", d_ie_mm=d, theta_ie_deg=th)

        self.push_screen(ChooseScreen("SELECT THE TRACKING STRATEGY (paper 1 Table 3)", options, current), done)

    def action_param(self) -> None:
        def done(result: tuple[str, float] | None) -> None:
            if result:
                self.last_param = result[0]
                self.send("set_param", name=result[0], value=result[1])

        self.push_screen(ParamScreen(self.param_choices, self.last_param), done)

    def action_load_path(self) -> None:
        def done(path: str | None) -> None:
            if path:
                self.send("load_path", file=path)

        self.push_screen(PathScreen(), done)

    # ---- simulated world (optional) ----------------------------------------------------------

    def _poll_world(self) -> None:
        path = self.world_control
        if path is None:
            return

        def run() -> None:
            self.post_message(WorldStatus(world_call(path, "status")))

        threading.Thread(target=run, name="console-world", daemon=True).start()

    def on_world_status(self, msg: WorldStatus) -> None:
        self.world = msg.reply
        self.world_panel.show({})

    def action_pedal(self, which: str) -> None:
        path = self.world_control
        if path is None:
            return
        result = (self.world or {}).get("result")
        pressed = not bool(result.get(which)) if isinstance(result, dict) else True
        label = f"sim pedal {which} pressed={pressed}"
        self.log_console("operator", f"→ {label}", "bold")

        def run() -> None:
            r = world_call(path, "pedal", which=which, pressed=pressed)
            reply = {"ok": bool(r.get("ok")), "reply": str(r.get("error") or "ok")}
            self.post_message(CommandReplied(label, reply))

        threading.Thread(target=run, name="console-pedal", daemon=True).start()
