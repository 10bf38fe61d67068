"""What the robot may do this cycle, decided from fresh inputs only (a pure function, tested exhaustively).

Precedence, safest first (paper 1 Fig. 6 and Fig. 10; ``docs/control-loop.md``): stop > hold > the active
motion source.

1. **STOPPED** — the firmware reports STOP or its run permit low, the robot's safety bits show a stop, or
   the robot can no longer be commanded (its command client failed or ended; the loop then asks the
   firmware to stop, :mod:`raess.control.loop`). The host never clears a stop; it waits for the operator
   (console) and the firmware.
2. **HOLD** — any input needed to move is stale or missing (firmware safety state, force zone, robot state,
   pedals). Stale means hold, never "keep the last command".
3. **HOLD** — the left pedal (the dead-man) is not held, or the console inhibits motion. This holds every
   motion source, not only following: a procedure move or a lens cleaning pauses where it is and goes on
   when the pedal is pressed again.
4. **CLEANING** — the right pedal started automatic lens cleaning (it runs to completion unless 1-3
   interrupt it).
5. **MOVE** — a procedure's motion source (bring-up: hand-eye poses, the approach of a procedure) is active.
6. **HOLD** — no following is set up yet, or the instrument is not tracked (tracker loss -> hover, paper 1
   Fig. 10).
7. **FOLLOW** — otherwise: the endoscope follows the instrument (or the loaded planned path).

Every decision carries a :class:`Status`: a stable code with a number and a text (the shape of MoveIt Servo's
``StatusCode``), recorded in the events, shown on the console and counted in the reports.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Self


class Mode(enum.Enum):
    STOPPED = "STOPPED"
    HOLD = "HOLD"
    MOVE = "MOVE"
    CLEANING = "CLEANING"
    FOLLOW = "FOLLOW"


class Status(enum.IntEnum):
    """The loop's status: the number is stable (reports and logs keep it), the text is what people read.

    0-9 motion, 20-39 hold, 40-49 stop."""

    text: str

    def __new__(cls, value: int, text: str) -> Self:
        obj = int.__new__(cls, value)
        obj._value_ = value
        obj.text = text
        return obj

    FOLLOWING = 0, "following the instrument"
    FOLLOWING_PATH = 1, "following the planned path"
    MOVING = 2, "procedure motion"
    CLEANING = 3, "lens cleaning (right pedal)"
    STARTING = 20, "starting"
    FIRMWARE_STALE = 21, "firmware safety state stale"
    FORCE_STALE = 22, "force zone stale"
    ROBOT_STALE = 23, "robot state stale"
    PEDALS_STALE = 24, "pedal state stale"
    LEFT_PEDAL_RELEASED = 30, "left pedal released (dead-man)"
    CONSOLE_INHIBIT = 31, "motion inhibited at the console"
    NOT_FOLLOWING = 32, "no motion source (following not set up)"
    INSTRUMENT_NOT_TRACKED = 33, "instrument not tracked"
    FIRMWARE_STOP = 40, "firmware stop"
    ROBOT_STOP = 41, "robot stop"
    ROBOT_COMMANDS_LOST = 42, "robot commands lost"

    @property
    def mode(self) -> Mode:
        """The mode each status belongs to."""
        if self >= 40:
            return Mode.STOPPED
        if self >= 20:
            return Mode.HOLD
        return {0: Mode.FOLLOW, 1: Mode.FOLLOW, 2: Mode.MOVE, 3: Mode.CLEANING}[int(self)]


@dataclass(frozen=True)
class Decision:
    status: Status
    detail: str = ""  # what the code alone does not say (the firmware's reason, the source's step)

    @property
    def mode(self) -> Mode:
        return self.status.mode

    @property
    def reason(self) -> str:
        return f"{self.status.text}: {self.detail}" if self.detail else self.status.text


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
    force_fresh: bool = True  # Force.Zone within its bus timeout
    source_active: bool = False  # a procedure's motion source is installed and not done
    source_name: str = ""
    following_ready: bool = True  # a following policy (instrument or planned path) is set up
    following_path: bool = False  # ... and it is a planned path


def decide(s: Situation) -> Decision:
    """The status for this cycle and why (recorded with every decision)."""
    if s.firmware_fresh and s.firmware_stop:
        return Decision(Status.FIRMWARE_STOP, s.firmware_reason)
    if s.robot_fresh and s.robot_stopped:
        return Decision(Status.ROBOT_STOP, s.robot_reason)
    if s.robot_commands_lost:
        return Decision(Status.ROBOT_COMMANDS_LOST, s.robot_commands_reason)
    for fresh, status in ((s.firmware_fresh, Status.FIRMWARE_STALE), (s.force_fresh, Status.FORCE_STALE),
                          (s.robot_fresh, Status.ROBOT_STALE), (s.pedals_fresh, Status.PEDALS_STALE)):  # fmt: skip
        if not fresh:
            return Decision(status)
    if not s.left_pedal_held:
        return Decision(Status.LEFT_PEDAL_RELEASED)
    if s.console_inhibit:
        return Decision(Status.CONSOLE_INHIBIT)
    if s.cleaning_active or s.cleaning_requested:
        return Decision(Status.CLEANING)
    if s.source_active:
        return Decision(Status.MOVING, s.source_name)
    if not s.following_ready:
        return Decision(Status.NOT_FOLLOWING)
    if not s.instrument_fresh and not s.following_path:
        return Decision(Status.INSTRUMENT_NOT_TRACKED)
    return Decision(Status.FOLLOWING_PATH if s.following_path else Status.FOLLOWING)
