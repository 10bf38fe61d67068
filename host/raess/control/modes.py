"""What the robot may do this cycle, decided from fresh inputs only (a pure function, tested exhaustively).

Precedence, safest first (architecture note, "Safety layers"; paper 1 Fig. 6 and Fig. 10):

1. **STOPPED** — the firmware reports STOP or its run permit low, the robot's safety bits show a stop, or
   the robot can no longer be commanded (its command client failed or ended; the loop then asks the
   firmware to stop, :mod:`raess.control.loop`). The host never clears a stop; it waits for the operator
   (console) and the firmware.
2. **HOLD** — any input needed to move is stale or missing (firmware safety state, robot state, pedals).
   Stale means hold, never "keep the last command".
3. **CLEANING** — the right pedal started automatic lens cleaning; it runs to completion inside the
   fixture unless 1 or 2 interrupt it.
4. **HOLD** — the left pedal (the dead-man) is not held, the console inhibits following, or the
   instrument is not tracked (tracker loss -> hover, paper 1 Fig. 10).
5. **FOLLOW** — otherwise: the endoscope follows the instrument.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Mode(enum.Enum):
    STOPPED = "STOPPED"
    HOLD = "HOLD"
    CLEANING = "CLEANING"
    FOLLOW = "FOLLOW"


@dataclass(frozen=True)
class Situation:
    """The loop's view of the world this cycle; every field is already judged fresh or not."""

    firmware_fresh: bool
    firmware_stop: bool  # SafetyState.State == STOP or RunPermit == 0
    firmware_reason: str
    robot_fresh: bool
    robot_stopped: bool  # safety_status_bits show a stop
    robot_reason: str
    pedals_fresh: bool
    left_pedal_held: bool
    cleaning_requested: bool  # a new right-pedal press (event counter advanced)
    cleaning_active: bool
    console_inhibit: bool
    instrument_fresh: bool
    robot_commands_lost: bool = False  # a robot command raised, or the command process ended
    robot_commands_reason: str = ""


def decide(s: Situation) -> tuple[Mode, str]:
    """The mode for this cycle and why (the reason is recorded with every decision)."""
    if s.firmware_fresh and s.firmware_stop:
        return Mode.STOPPED, f"firmware stop: {s.firmware_reason}"
    if s.robot_fresh and s.robot_stopped:
        return Mode.STOPPED, f"robot stop: {s.robot_reason}"
    if s.robot_commands_lost:
        return Mode.STOPPED, f"robot commands lost: {s.robot_commands_reason}"
    if not s.firmware_fresh:
        return Mode.HOLD, "firmware safety state stale"
    if not s.robot_fresh:
        return Mode.HOLD, "robot state stale"
    if not s.pedals_fresh:
        return Mode.HOLD, "pedal state stale"
    if s.cleaning_active or s.cleaning_requested:
        return Mode.CLEANING, "lens cleaning (right pedal)"
    if not s.left_pedal_held:
        return Mode.HOLD, "left pedal released (dead-man)"
    if s.console_inhibit:
        return Mode.HOLD, "following inhibited at the console"
    if not s.instrument_fresh:
        return Mode.HOLD, "instrument not tracked"
    return Mode.FOLLOW, "following the instrument"
