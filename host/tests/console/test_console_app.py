"""The console app, headless, against a fake host on a real operator socket: what it shows, what it sends."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from raess.config import Config
from raess.console.app import ConsoleApp
from raess.console.demo import FakeHost
from raess.console.dialogs import ChooseScreen, ConfirmClearStop, ParamScreen, PathScreen
from raess.console.widgets import EventLog, Panel, ReplyLine, SafetyBanner
from textual.pilot import Pilot
from textual.widgets import Input, Label, OptionList, Select

pytestmark = pytest.mark.timeout(30)

P = Pilot[Any]


def banner(app: ConsoleApp) -> SafetyBanner:
    return app.query_one(SafetyBanner)


def reply_text(app: ConsoleApp) -> str:
    return app.query_one(ReplyLine).text


def log_text(app: ConsoleApp) -> str:
    return "\n".join(app.query_one(EventLog).entries)


def test_banner_follows_the_mode_and_names_the_stop_reason(
    app: ConsoleApp, host: FakeHost, drive: Any, until: Any
) -> None:
    async def body(pilot: P) -> None:
        b = banner(app)
        await until(pilot, lambda: b.has_class("-follow"), "green FOLLOWING")
        assert "FOLLOWING" in b.banner.text
        host.update(mode="HOLD", reason="left pedal released")
        await until(pilot, lambda: b.has_class("-hold"), "amber HOLD")
        assert "left pedal released" in b.banner.text and not b.has_class("-follow")
        host.update(mode="CLEANING", reason="lens cleaning")
        await until(pilot, lambda: b.has_class("-cleaning"), "blue CLEANING")
        host.update(mode="STOPPED", reason="firmware stop", firmware={"reason": "FORCE_HIGH", "latched": True})
        await until(pilot, lambda: b.has_class("-stopped"), "red STOPPED")
        assert "STOPPED" in b.banner.text and "FORCE_HIGH" in b.banner.text and "firmware stop" in b.banner.text
        assert len([c for c in ("-follow", "-hold", "-cleaning", "-stopped", "-lost") if b.has_class(c)]) == 1

    drive(app, body)


def test_connection_lost_after_one_second_without_status(
    app: ConsoleApp, host: FakeHost, drive: Any, until: Any
) -> None:
    async def body(pilot: P) -> None:
        b = banner(app)
        await until(pilot, lambda: b.has_class("-follow"), "FOLLOWING")
        host.publishing.clear()
        t0 = time.monotonic()
        await until(pilot, lambda: b.has_class("-lost"), "CONNECTION LOST", timeout_s=3.0)
        assert time.monotonic() - t0 >= 0.85  # not before ~1 s of silence (last status up to 50 ms before t0)
        assert "CONNECTION LOST" in b.banner.text
        assert all(p.has_class("-stale") for p in app.query(Panel))
        host.publishing.set()
        await until(pilot, lambda: b.has_class("-follow"), "FOLLOWING again once statuses resume")
        assert not any(p.has_class("-stale") for p in app.query(Panel))

    drive(app, body)


def test_no_host_at_all(cfg: Config, sock_dir: str, drive: Any, until: Any) -> None:
    app = ConsoleApp(str(Path(sock_dir) / "nobody.sock"), config=cfg)

    async def body(pilot: P) -> None:
        b = banner(app)
        assert b.has_class("-lost") and "WAITING" in b.banner.text
        await until(pilot, lambda: "CONNECTION LOST" in b.banner.text, "CONNECTION LOST", timeout_s=3.0)
        await pilot.press("s")
        await until(pilot, lambda: "stop" in reply_text(app), "the STOP failure")
        assert "REFUSED" in reply_text(app) and "cannot connect" in reply_text(app)
        assert app.query_one(ReplyLine).has_class("-refused")

    drive(app, body, wait_status=False)


def test_s_and_space_send_stop_at_once(app: ConsoleApp, host: FakeHost, drive: Any, until: Any) -> None:
    async def body(pilot: P) -> None:
        await pilot.press("s")
        await until(pilot, lambda: len(host.commands("stop")) == 1, "stop at the host", timeout_s=1.0)
        assert host.commands("stop") == [{"cmd": "stop"}]
        await until(pilot, lambda: banner(app).has_class("-stopped"), "the STOPPED banner")
        await pilot.press("space")
        await until(pilot, lambda: len(host.commands("stop")) == 2, "a second stop (space)", timeout_s=1.0)
        assert len(app.screen_stack) == 1  # no dialog: STOP needs no confirmation

    drive(app, body)


def test_f_toggles_inhibit(app: ConsoleApp, host: FakeHost, drive: Any, until: Any) -> None:
    async def body(pilot: P) -> None:
        await pilot.press("f")
        await until(pilot, lambda: host.commands("inhibit"), "inhibit at the host")
        assert host.commands("inhibit")[0]["value"] is True
        await until(pilot, lambda: app.status and app.status["inhibit"] is True, "inhibit in the status")
        assert "inhibited" in banner(app).banner.text
        await pilot.press("f")
        await until(pilot, lambda: len(host.commands("inhibit")) == 2, "the second inhibit")
        assert host.commands("inhibit")[1]["value"] is False

    drive(app, body)


def test_clear_stop_confirms_with_the_reason_and_shows_the_refusal(
    app: ConsoleApp, host: FakeHost, drive: Any, until: Any
) -> None:
    host.update(mode="STOPPED", reason="firmware stop", firmware={"reason": "FORCE_HIGH", "latched": True})
    host.replies["clear_stop"] = {"ok": False, "reply": "REFUSED_UNSAFE: force above eps_L"}

    async def body(pilot: P) -> None:
        await until(pilot, lambda: banner(app).has_class("-stopped"), "STOPPED")
        await pilot.press("x")
        await until(pilot, lambda: isinstance(app.screen, ConfirmClearStop), "the confirmation dialog")
        assert "FORCE_HIGH" in str(app.screen.query_one("#question", Label).content)
        await pilot.press("enter")  # the focus is on Cancel: Enter does not clear
        await until(pilot, lambda: not isinstance(app.screen, ConfirmClearStop), "the dialog closing")
        await pilot.pause(0.2)
        assert host.commands("clear_stop") == []
        await pilot.press("x")
        await until(pilot, lambda: isinstance(app.screen, ConfirmClearStop), "the dialog again")
        await pilot.press("y")
        await until(pilot, lambda: host.commands("clear_stop"), "clear_stop at the host")
        assert host.commands("clear_stop") == [{"cmd": "clear_stop", "reason": "FORCE_HIGH"}]
        await until(pilot, lambda: "REFUSED_UNSAFE" in reply_text(app), "the refusal on screen")
        assert app.query_one(ReplyLine).has_class("-refused")
        assert "REFUSED_UNSAFE: force above eps_L" in log_text(app)
        assert banner(app).has_class("-stopped")  # a refused clear changes nothing

    drive(app, body)


def test_threshold_out_of_range_is_rejected_without_sending(
    app: ConsoleApp, host: FakeHost, drive: Any, until: Any
) -> None:
    host.replies["set_param"] = {"ok": False, "reply": "NACK_RELATION: eps_low must stay below eps_high"}

    async def body(pilot: P) -> None:
        await pilot.press("e")
        await until(pilot, lambda: isinstance(app.screen, ParamScreen), "the parameter form")
        form = app.screen
        form.query_one("#name", Select).value = "HOST_TIMEOUT_MS"
        await pilot.pause(0.05)
        assert "20 .. 1000 ms" in str(form.query_one("#range", Label).content)
        await pilot.press(*"5000", "enter")
        await pilot.pause(0.2)
        assert "outside 20 .. 1000" in form.error
        assert isinstance(app.screen, ParamScreen)  # the form stays open
        assert host.commands("set_param") == []
        form.query_one("#name", Select).value = "FORCE_EPS_LOW"
        form.query_one("#value", Input).value = ""
        await pilot.press(*"4.5", "enter")
        await until(pilot, lambda: host.commands("set_param"), "set_param at the host")
        assert host.commands("set_param") == [{"cmd": "set_param", "name": "FORCE_EPS_LOW", "value": 4.5}]
        await until(pilot, lambda: "NACK_RELATION" in reply_text(app), "the firmware's nack")
        assert "eps_low must stay below eps_high" in reply_text(app)

    drive(app, body)


def test_profile_selection_moves_the_force_marks(
    app: ConsoleApp, host: FakeHost, cfg: Config, drive: Any, until: Any
) -> None:
    target = cfg.profile("frontal-sinus")

    async def body(pilot: P) -> None:
        force = app.query_one("#force", Panel)
        default = cfg.profile(cfg["firmware"]["default_profile"])
        assert f"ε_H {default['eps_high_n']:.2f} N" in force.text.plain
        await pilot.press("p")
        await until(pilot, lambda: isinstance(app.screen, ChooseScreen), "the profile list")
        ol = app.screen.query_one(OptionList)
        assert ol.option_count == len(cfg.tissue_names)
        ol.highlighted = cfg.tissue_names.index("frontal-sinus")
        await pilot.press("enter")
        await until(pilot, lambda: host.commands("profile"), "profile at the host")
        assert host.commands("profile") == [{"cmd": "profile", "name": "frontal-sinus"}]
        await until(pilot, lambda: "frontal-sinus" in force.text.plain, "the new profile shown")
        plain = force.text.plain
        assert f"ε_L {target['eps_low_n']:.2f} N" in plain and f"ε_H {target['eps_high_n']:.2f} N" in plain
        bar_line = next(line for line in plain.splitlines() if line.startswith("["))
        width = len(bar_line) - 2
        full = 1.5 * target["eps_high_n"]
        assert bar_line.index("L") - 1 == round(target["eps_low_n"] / full * width)
        assert bar_line.index("H") - 1 == round(target["eps_high_n"] / full * width)

    drive(app, body)


def test_strategy_choice_sends_one_of_the_nine(app: ConsoleApp, host: FakeHost, drive: Any, until: Any) -> None:
    async def body(pilot: P) -> None:
        await pilot.press("t")
        await until(pilot, lambda: isinstance(app.screen, ChooseScreen), "the strategy list")
        ol = app.screen.query_one(OptionList)
        assert ol.option_count == 9
        assert ol.highlighted == 4  # the configured 10 mm / 45 deg
        ol.highlighted = 0
        await pilot.press("enter")
        await until(pilot, lambda: host.commands("strategy"), "strategy at the host")
        assert host.commands("strategy") == [{"cmd": "strategy", "d_ie_mm": 5.0, "theta_ie_deg": 30.0}]

    drive(app, body)


def test_load_path_sends_an_existing_file(
    app: ConsoleApp, host: FakeHost, sock_dir: str, drive: Any, until: Any
) -> None:
    plan = Path(sock_dir) / "plan.json"
    plan.write_text("{}")

    async def body(pilot: P) -> None:
        await pilot.press("l")
        await until(pilot, lambda: isinstance(app.screen, PathScreen), "the path input")
        app.screen.query_one(Input).value = "/no/such/plan.json"
        await pilot.press("enter")
        await pilot.pause(0.1)
        assert "no such file" in str(app.screen.query_one("#error", Label).content)
        app.screen.query_one(Input).value = str(plan)
        await pilot.press("enter")
        await until(pilot, lambda: host.commands("load_path"), "load_path at the host")
        assert host.commands("load_path") == [{"cmd": "load_path", "file": str(plan.resolve())}]

    drive(app, body)


def test_host_events_are_logged_once_newest_last(app: ConsoleApp, host: FakeHost, drive: Any, until: Any) -> None:
    async def body(pilot: P) -> None:
        events = list(host.status["events"])
        host.update(events=[*events, {"t": 1300.0, "kind": "stop", "text": "FORCE_HIGH latched"}])
        await until(pilot, lambda: "FORCE_HIGH latched" in log_text(app), "the new event")
        await pilot.pause(0.3)  # several more statuses carrying the same events
        text = log_text(app)
        assert text.count("FORCE_HIGH latched") == 1 and text.count("HOLD -> FOLLOW") == 1
        assert text.index("HOLD -> FOLLOW") < text.index("FORCE_HIGH latched")

    drive(app, body)


class FakeWorld:
    """The simulated world's control socket, enough for the console: ``status`` and ``pedal``."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.pedals = {"left": False, "right": False}
        self.received: list[dict[str, Any]] = []
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.bind(path)
        self._sock.listen(4)
        self._sock.settimeout(0.1)
        self._stop = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except (TimeoutError, OSError):
                continue
            with conn, conn.makefile("rwb", buffering=0) as f:
                req = json.loads(f.readline())
                self.received.append(req)
                if req["cmd"] == "pedal":
                    self.pedals[req["which"]] = bool(req["pressed"])
                result = {
                    "t": 12.0,
                    "tip_mm": [1.0, 2.0, 3.0],
                    "force_n": [0.0, 0.0, 0.5],
                    "permit": True,
                    **self.pedals,
                }
                f.write((json.dumps({"ok": True, "result": result}) + "\n").encode())

    def close(self) -> None:
        self._stop.set()
        self._sock.close()


def test_world_panel_and_simulated_pedals(host: FakeHost, cfg: Config, sock_dir: str, drive: Any, until: Any) -> None:
    world = FakeWorld(str(Path(sock_dir) / "world.sock"))
    app = ConsoleApp(host.sock.path, world_control=world.path, config=cfg)

    async def body(pilot: P) -> None:
        panel = app.query_one("#world", Panel)
        await until(pilot, lambda: "permit" in panel.text.plain, "the world panel")
        await pilot.press("1")
        await until(pilot, lambda: world.pedals["left"], "the simulated left pedal pressed")
        await until(pilot, lambda: "left HELD" in panel.text.plain, "the pedal shown", timeout_s=2.0)
        await pilot.press("1")
        await until(pilot, lambda: not world.pedals["left"], "the simulated left pedal released")

    try:
        drive(app, body)
    finally:
        world.close()


def test_pedal_keys_do_nothing_without_a_world(app: ConsoleApp, host: FakeHost, drive: Any) -> None:
    async def body(pilot: P) -> None:
        await pilot.press("1", "2")
        await pilot.pause(0.1)
        assert app.sent == [] and host.received == []

    drive(app, body)
