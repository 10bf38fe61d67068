"""The operator console on the live simulated OR, driven by Textual's headless test driver against a real
``raess sim all``: keys pressed, the screen read, the robot's own record checked.

The OR of the mode tests (world, native firmware, the real host in its own process); the console app runs
headless on the host's operator socket. What the operator sees is read off the screen; what the robot did is
read from the world's record, never from the host.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from raess.console.app import ConsoleApp
from raess.console.dialogs import ConfirmClearStop
from raess.console.widgets import ReplyLine, SafetyBanner
from raess.scenarios.operating_room import OperatingRoom, operating_room
from raess.scenarios.world_record import rest_after
from textual.pilot import Pilot

ROBOT_HOST = "127.0.0.76"
P = Pilot[Any]


@pytest.fixture(scope="module")
def orr(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OperatingRoom]:
    with operating_room(tmp_path_factory.mktemp("console-live"), ROBOT_HOST) as room:
        yield room


async def until(pilot: P, cond: Callable[[], object], what: str, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await pilot.pause(0.05)


def drive(orr: OperatingRoom, body: Callable[[ConsoleApp, P], Awaitable[None]], shot: Path) -> None:
    app = ConsoleApp(orr.operator, config=orr.cfg, world_control=orr.world_control)

    async def main() -> None:
        async with app.run_test(size=(160, 50)) as pilot:
            try:
                await until(pilot, lambda: app.status is not None, "the first status from the host")
                await body(app, pilot)
            finally:
                await pilot.pause(0.05)
                app.save_screenshot(shot.name, str(shot.parent))

    asyncio.run(main())


def _permit_events(orr: OperatingRoom, value: bool, after_mono: float) -> list[dict]:
    rec = orr.record()
    return [e for e in rec.world_events if e.get("kind") == "permit" and e["value"] is value
            and float(e.get("mono", 0)) >= after_mono]  # fmt: skip


@pytest.mark.timeout(90, func_only=True)
def test_stop_key_stops_the_robot_and_the_confirmed_clear_lets_it_follow_again(
    orr: OperatingRoom, tmp_path: Path
) -> None:
    """Following: ``s`` -> the banner turns red, the world's permit drops and the TCP comes to rest; ``x`` then
    ``y`` (the confirmation) -> the permit is back and, pedal held, the robot follows again."""
    orr.start_following()

    async def body(app: ConsoleApp, pilot: P) -> None:
        banner = app.query_one(SafetyBanner)
        await until(pilot, lambda: banner.has_class("-follow"), "the green FOLLOWING banner", 10.0)
        await pilot.pause(1.5)
        t_stop = time.monotonic()
        await pilot.press("s")
        await until(pilot, lambda: banner.has_class("-stopped"), "the red STOPPED banner")
        assert "OPERATOR_STOP" in banner.banner.text, banner.banner.text
        await pilot.pause(1.5)
        drops = _permit_events(orr, False, t_stop)
        assert drops, "the world never saw the permit drop after the console's stop"
        rec = orr.record()
        w = rec.world_time(t_stop)
        assert rest_after(rec, w, w + 1.4) < 1.0, "the TCP did not come to rest after the console's stop"
        t_clear = time.monotonic()
        await pilot.press("x")
        await until(pilot, lambda: isinstance(app.screen, ConfirmClearStop), "the confirmation dialog")
        await pilot.press("y")
        await until(pilot, lambda: banner.has_class("-follow"), "FOLLOWING again after the clear", 10.0)
        await pilot.pause(1.5)
        assert _permit_events(orr, True, t_clear), "the world never saw the permit come back"
        rec = orr.record()
        w = rec.world_time(time.monotonic())
        assert rec.max_speed(w - 1.2, w) > 1.0, "the robot did not follow again after the clear"

    drive(orr, body, tmp_path / "console_live_stop_clear.svg")


@pytest.mark.timeout(90, func_only=True)
def test_a_clear_while_the_force_is_high_is_refused_on_screen_and_the_robot_stays_stopped(
    orr: OperatingRoom, tmp_path: Path
) -> None:
    """The tissue pushes back above eps_H: the banner says FORCE_HIGH; a confirmed clear while the force is
    still above eps_L is refused by the firmware, the refusal is on screen, the permit stays low; once the
    force is gone the same keys clear it."""
    orr.start_following()
    al = orr.allow

    async def body(app: ConsoleApp, pilot: P) -> None:
        banner = app.query_one(SafetyBanner)
        await until(pilot, lambda: banner.has_class("-follow"), "FOLLOWING", 10.0)
        orr.ctl.call("force", newtons=[0.0, 0.0, 1.5 * al.eps_high_n])
        await until(pilot, lambda: banner.has_class("-stopped") and "FORCE_HIGH" in banner.banner.text,
                    "the FORCE_HIGH stop on the banner")  # fmt: skip
        t_try = time.monotonic()
        await pilot.press("x")
        await until(pilot, lambda: isinstance(app.screen, ConfirmClearStop), "the confirmation dialog")
        await pilot.press("y")
        reply = app.query_one(ReplyLine)
        await until(pilot, lambda: reply.has_class("-refused"), "the refusal on screen")
        await pilot.pause(1.0)
        assert not _permit_events(orr, True, t_try), "a clear under force brought the permit back"
        assert banner.has_class("-stopped")
        orr.ctl.call("force", newtons=None)
        await pilot.pause(0.5)
        await pilot.press("x")
        await until(pilot, lambda: isinstance(app.screen, ConfirmClearStop), "the dialog again")
        await pilot.press("y")
        await until(pilot, lambda: not banner.has_class("-stopped"), "the stop cleared", 10.0)

    drive(orr, body, tmp_path / "console_live_force_refused.svg")
