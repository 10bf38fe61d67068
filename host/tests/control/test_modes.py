"""Mode precedence over every combination of inputs: nothing unsafe ever yields motion (stop > hold > source)."""

from __future__ import annotations

import itertools
from dataclasses import fields

import pytest
from raess.control.modes import Mode, Situation, Status, decide

pytestmark = pytest.mark.timeout(60)
BOOL_FIELDS = [f.name for f in fields(Situation) if f.type in (bool, "bool")]


def all_situations():
    for combo in itertools.product([False, True], repeat=len(BOOL_FIELDS)):
        yield Situation(firmware_reason="X", robot_reason="Y", **dict(zip(BOOL_FIELDS, combo, strict=True)))


def test_every_combination() -> None:
    count = 0
    for s in all_situations():
        count += 1
        d = decide(s)
        mode = d.mode
        if mode in (Mode.FOLLOW, Mode.CLEANING, Mode.MOVE):
            # every motion source needs every safety input fresh, no stop anywhere, the dead-man held and no
            # inhibit at the console
            assert s.firmware_fresh and s.force_fresh and s.robot_fresh and s.pedals_fresh, d.reason
            assert not s.firmware_stop and not s.robot_stopped and not s.robot_commands_lost, d.reason
            assert s.left_pedal_held and not s.console_inhibit, d.reason
        if mode is Mode.FOLLOW:
            assert s.following_ready and (s.instrument_fresh or s.following_path)
            assert not s.cleaning_active and not s.cleaning_requested and not s.source_active
        if mode is Mode.MOVE:
            assert s.source_active and not s.cleaning_active and not s.cleaning_requested
        if (s.firmware_fresh and s.firmware_stop) or (s.robot_fresh and s.robot_stopped) or s.robot_commands_lost:
            assert mode is Mode.STOPPED
        assert d.reason and d.status.mode is mode
    assert count == 2 ** len(BOOL_FIELDS)


def test_reasons_name_the_cause() -> None:
    ok = dict.fromkeys(BOOL_FIELDS, False) | {
        "firmware_fresh": True, "robot_fresh": True, "pedals_fresh": True, "left_pedal_held": True,
        "instrument_fresh": True, "force_fresh": True, "following_ready": True,
    }  # fmt: skip
    base = Situation(firmware_reason="FORCE_HIGH", robot_reason="safeguard stop", **ok)
    assert decide(base).reason == "following the instrument"
    cases = {
        "firmware_stop": (Status.FIRMWARE_STOP, "firmware stop: FORCE_HIGH"),
        "robot_stopped": (Status.ROBOT_STOP, "robot stop: safeguard stop"),
        "left_pedal_held": (Status.LEFT_PEDAL_RELEASED, "dead-man"),
        "instrument_fresh": (Status.INSTRUMENT_NOT_TRACKED, "not tracked"),
        "console_inhibit": (Status.CONSOLE_INHIBIT, "inhibited"),
        "pedals_fresh": (Status.PEDALS_STALE, "pedal state stale"),
        "force_fresh": (Status.FORCE_STALE, "force zone stale"),
        "robot_commands_lost": (Status.ROBOT_COMMANDS_LOST, "robot commands lost"),
        "following_ready": (Status.NOT_FOLLOWING, "no motion source"),
        "source_active": (Status.MOVING, "procedure motion"),
        "following_path": (Status.FOLLOWING_PATH, "planned path"),
    }
    for name, (status, text) in cases.items():
        d = decide(Situation(**{**base.__dict__, name: not getattr(base, name)}))
        assert d.status is status and text in d.reason, name


def test_status_codes_are_stable() -> None:
    """Reports and logs keep the numbers: they never change meaning."""
    assert {s.name: int(s) for s in Status} == {
        "FOLLOWING": 0, "FOLLOWING_PATH": 1, "MOVING": 2, "CLEANING": 3, "STARTING": 20, "FIRMWARE_STALE": 21,
        "FORCE_STALE": 22, "ROBOT_STALE": 23, "PEDALS_STALE": 24, "LEFT_PEDAL_RELEASED": 30,
        "CONSOLE_INHIBIT": 31, "NOT_FOLLOWING": 32, "INSTRUMENT_NOT_TRACKED": 33, "FIRMWARE_STOP": 40,
        "ROBOT_STOP": 41, "ROBOT_COMMANDS_LOST": 42,
    }  # fmt: skip
