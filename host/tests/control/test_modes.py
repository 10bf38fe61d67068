"""Mode precedence over every combination of inputs: nothing unsafe ever yields motion."""

from __future__ import annotations

import itertools
from dataclasses import fields

import pytest
from raess.control.modes import Mode, Situation, decide

pytestmark = pytest.mark.timeout(60)
BOOL_FIELDS = [f.name for f in fields(Situation) if f.type in (bool, "bool")]


def all_situations():
    for combo in itertools.product([False, True], repeat=len(BOOL_FIELDS)):
        yield Situation(firmware_reason="X", robot_reason="Y", **dict(zip(BOOL_FIELDS, combo, strict=True)))


def test_every_combination() -> None:
    count = 0
    for s in all_situations():
        count += 1
        mode, reason = decide(s)
        moving = mode in (Mode.FOLLOW, Mode.CLEANING)
        if moving:
            # motion needs every safety input fresh and no stop anywhere
            assert s.firmware_fresh and s.robot_fresh and s.pedals_fresh, reason
            assert not s.firmware_stop and not s.robot_stopped, reason
        if mode is Mode.FOLLOW:
            # following needs the dead-man held, no inhibit, and a tracked instrument
            assert s.left_pedal_held and not s.console_inhibit and s.instrument_fresh
            assert not s.cleaning_active and not s.cleaning_requested
        if (s.firmware_fresh and s.firmware_stop) or (s.robot_fresh and s.robot_stopped) or s.robot_commands_lost:
            assert mode is Mode.STOPPED
        assert reason
    assert count == 2 ** len(BOOL_FIELDS)


def test_reasons_name_the_cause() -> None:
    ok = dict.fromkeys(BOOL_FIELDS, False) | {
        "firmware_fresh": True, "robot_fresh": True, "pedals_fresh": True, "left_pedal_held": True,
        "instrument_fresh": True,
    }  # fmt: skip
    base = Situation(firmware_reason="FORCE_HIGH", robot_reason="safeguard stop", **ok)
    assert decide(base) == (Mode.FOLLOW, "following the instrument")
    cases = {
        "firmware_stop": "firmware stop: FORCE_HIGH",
        "robot_stopped": "robot stop: safeguard stop",
        "left_pedal_held": "dead-man",
        "instrument_fresh": "not tracked",
        "console_inhibit": "inhibited",
        "pedals_fresh": "pedal state stale",
        "robot_commands_lost": "robot commands lost",
    }
    for name, text in cases.items():
        s = Situation(**{**base.__dict__, name: not getattr(base, name)})
        assert text in decide(s)[1], name
