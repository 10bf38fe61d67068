"""What a procedure (bring-up, the CT registration) asks of the running control loop, and waits for.

The procedures never touch the bus or the robot themselves: the host's control loop runs from bring-up on
(:class:`raess.control.runtime.HostRuntime`) and services the link in every cycle. A procedure reads what
the loop has seen (tracker frames, the robot's state, the firmware's frames), asks it to move
(:meth:`Service.move_to` installs a motion source, :mod:`raess.control.sources`) and waits. The loop's
precedence applies to every procedure motion: a stop, a stale input or a released left pedal holds it.

A stop during a procedure: with ``halt_on_stop`` (scenarios, tests) the procedure ends with the stop's
reason; without it (the host at the operator's console) it waits for the operator's clear, and the step it
halted at resumes from where the robot then is. No procedure ever clears a stop other than the firmware's
own power-on stop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from raess.bus import Link
from raess.control.runtime import HostRuntime
from raess.devices.robot import RobotState, describe_safety
from raess.devices.tracker import TrackerFrame

POLL_S = 0.01
POWER_ON = "POWER_ON"


class ProcedureError(RuntimeError):
    """A procedure could not be completed; the message says which step and why."""


class BringUpHalted(ProcedureError):
    """A stop other than the firmware's power-on stop is latched: only the operator may clear it."""


@dataclass
class Service:
    runtime: HostRuntime
    halt_on_stop: bool = True
    move_timeout_s: float = 60.0  # with halt_on_stop: a move that has not arrived by then is an error

    @property
    def link(self) -> Link:
        return self.runtime.link

    @property
    def frames(self) -> list[TrackerFrame]:
        """The newest tracker frames the loop has taken (it trims them; ``frames.clear()`` starts afresh)."""
        return self.runtime.loop.frames

    def state(self) -> RobotState:
        """The robot's state as the loop last read it."""
        deadline = time.monotonic() + 2.0
        while (st := self.runtime.loop.last_robot) is None:
            if time.monotonic() > deadline:
                raise ProcedureError("the control loop has not read the robot's state")
            self.wait(POLL_S)
        return st

    def wait(self, seconds: float) -> None:
        """Wait while the loop runs (it keeps the heartbeat); an ended loop is an error."""
        self.runtime.run(seconds)

    # ---- bring-up step 1: the firmware's power-on stop --------------------------------------------------
    def clear_power_on_stop(self, timeout: float = 5.0) -> None:
        """Clear the firmware's reset stop (authenticated StopClearReq, ClearReason POWER_ON) and wait for NORMAL
        with the permit up and the robot's safeguard released.

        Only the power-on stop: any other latched reason (a HOST_LOST a crashed host left behind, an operator
        or force stop) halts bring-up, recorded and shown, for the operator to clear."""
        rt = self.runtime
        end = time.monotonic() + timeout
        next_try, halted = 0.0, ""
        while True:
            st = rt.link.latest("SafetyState")
            fresh = rt.link.is_fresh("SafetyState")
            robot = rt.loop.last_robot
            released = robot is not None and not robot.stopped  # the permit has reached the safeguard input
            if st and fresh and st.signals["State"] != "STOP" and st.signals["RunPermit"] and released:
                if halted:
                    rt.event("bringup", f"the operator cleared {halted}: bring-up goes on")
                return
            if st and fresh and st.signals["Latched"]:
                reason = str(st.signals["Reason"])
                if reason != POWER_ON:
                    if reason != halted:
                        halted = reason
                        rt.session.event("bringup_halted", step="power-on clear", reason=reason)
                        rt.event("bringup", f"halted: the firmware's stop is latched with {reason}, not its "
                                            "power-on stop; the operator must clear it")  # fmt: skip
                    if self.halt_on_stop:
                        raise BringUpHalted(
                            f"bring-up halted: the firmware's stop is latched with reason {reason}, not its "
                            "power-on stop; only the operator may clear it"
                        )
                elif time.monotonic() >= next_try:
                    rt.call_soon(lambda: rt.link.send_command("StopClearReq", ClearReason=POWER_ON))
                    next_try = time.monotonic() + 0.3
            if not halted and time.monotonic() > end:
                raise ProcedureError(
                    f"the firmware did not clear its power-on stop (last state: {st.signals if st else 'none'})"
                )
            self.wait(POLL_S)

    # ---- motion -------------------------------------------------------------------------------------------
    def move_to(self, pose_4x4_mm: np.ndarray, name: str = "procedure move") -> None:
        """Move the TCP to a 4x4 pose (mm) through the loop (a straight line and a slerp, bring-up limits)."""
        rt = self.runtime
        src = rt.move(pose_4x4_mm, name)
        t0 = time.monotonic()
        try:
            while not src.done:
                if rt.stopped:
                    why = self._why_stopped()
                    if self.halt_on_stop:
                        raise ProcedureError(f"the robot stopped during {name}: {why}")
                    self._wait_for_clear(name, why)
                    t0 = time.monotonic()
                if self.halt_on_stop and time.monotonic() - t0 > self.move_timeout_s:
                    raise ProcedureError(f"{name} did not arrive in {self.move_timeout_s:.0f} s ({rt.loop.reason})")
                self.wait(POLL_S)
        finally:
            rt.end_move(src)

    def _wait_for_clear(self, step: str, why: str) -> None:
        rt = self.runtime
        rt.session.event("bringup_halted", step=step, reason=why)
        rt.event("bringup", f"halted at {step} ({why}): waiting for the operator's clear")
        while rt.stopped:
            self.wait(POLL_S)
        rt.event("bringup", f"the stop was cleared: {step} goes on")

    def _why_stopped(self) -> str:
        """The loop's status, the robot's safety status and the firmware's last safety state."""
        st = self.link.latest("SafetyState")
        fw = (f"firmware {st.signals['State']} ({st.signals['Reason']}), run permit {st.signals['RunPermit']}"
              if st else "no safety state from the firmware")  # fmt: skip
        robot = self.runtime.loop.last_robot
        rb = describe_safety(robot.safety_bits) if robot else "no robot state"
        return f"{self.runtime.loop.reason}; robot {rb}; {fw}"

    # ---- tracker --------------------------------------------------------------------------------------------
    def mean_pose(self, tool: str, seconds: float = 0.5) -> np.ndarray:
        """Average of a tool's tracked poses over a short dwell (position mean, rotation mean)."""
        self.frames.clear()
        self.wait(seconds)
        poses = [f.poses[tool] for f in list(self.frames) if f.poses.get(tool) is not None]
        if len(poses) < 3:
            raise ProcedureError(f"the tracker saw {tool!r} in only {len(poses)} frames of {seconds} s")
        out = np.eye(4)
        out[:3, 3] = np.mean([p[:3, 3] for p in poses], axis=0)
        out[:3, :3] = Rotation.from_matrix([p[:3, :3] for p in poses]).mean().as_matrix()
        return out
