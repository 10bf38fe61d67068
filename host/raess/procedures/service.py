"""Keeping the link alive while a procedure runs: heartbeat, bus, tracker, and servoL motion in small steps.

Procedures never use blocking moves (a blocking ur-rtde call would starve the 50 Hz heartbeat and the
firmware would stop the robot, rightly). They move by servoL at the robot's rate along a straight line and
a slerp, at a limited speed, servicing the link every cycle.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from raess.bus import Link, Received
from raess.devices.robot import RobotClient, RobotState, describe_safety
from raess.devices.tracker import TrackerClient, TrackerFrame
from raess.heartbeat import Heartbeat


class ProcedureError(RuntimeError):
    """A procedure could not be completed; the message says which step and why."""


@dataclass
class Service:
    link: Link
    robot: RobotClient
    tracker: TrackerClient
    period_s: float = 0.008
    frames: list[TrackerFrame] = field(default_factory=list)
    on_frame: list[Callable[[Received], None]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._beats = Heartbeat(self.link)

    def tick(self) -> None:
        self._beats.beat(self.link.clock())  # time.monotonic, unless a test drives the link's clock
        for r in self.link.drain(self.period_s / 2):  # never so long that the heartbeat is late (Link.drain)
            if isinstance(r, Received):
                for f in self.on_frame:
                    f(r)
        self.frames += self.tracker.poll()
        del self.frames[:-200]

    @contextlib.contextmanager
    def keepalive(self) -> Iterator[None]:
        """Service the link from a thread while the caller computes (no motion is commanded meanwhile).

        The host must never go quiet for the firmware's host timeout: a pause there is a HOST_LOST stop,
        which only the operator may clear.
        """
        stop = threading.Event()

        def run() -> None:
            while not stop.is_set():
                self.tick()
                time.sleep(0.005)

        th = threading.Thread(target=run, name="keepalive", daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join()

    def wait(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.robot.service()  # a hold posted behind a spinning command goes out without waiting for a read
            self.tick()
            time.sleep(self.period_s)

    def clear_power_on_stop(self, timeout: float = 5.0) -> None:
        """Authenticated StopClearReq for the firmware's reset stop; waits for NORMAL with the permit up."""
        end = time.monotonic() + timeout
        next_try = 0.0
        while time.monotonic() < end:
            self.tick()
            st = self.link.latest("SafetyState")
            if st and st.signals["State"] != "STOP" and st.signals["RunPermit"] and not self.robot.read().stopped:
                return  # the firmware's permit is up and has reached the robot's safeguard input
            if st and st.signals["Latched"] and time.monotonic() >= next_try:
                self.link.send_command("StopClearReq", ClearReason=str(st.signals["Reason"]))
                next_try = time.monotonic() + 0.3
            time.sleep(self.period_s)
        st = self.link.latest("SafetyState")
        raise ProcedureError(f"the firmware did not clear its stop (last state: {st.signals if st else 'none'})")

    def move_to(self, pose_4x4_mm: np.ndarray, speed_mm_s: float = 40.0, turn_deg_s: float = 20.0) -> None:
        """Straight-line / slerp motion of the TCP to a 4x4 pose (mm), by servoL at the robot's rate."""
        start = self.robot.read()
        p0, p1 = start.tcp_pose[:3] * 1000.0, pose_4x4_mm[:3, 3]
        r0 = Rotation.from_rotvec(start.tcp_pose[3:])
        r1 = Rotation.from_matrix(pose_4x4_mm[:3, :3])
        dist = float(np.linalg.norm(p1 - p0))
        angle = float(np.degrees((r0.inv() * r1).magnitude()))
        duration = max(dist / speed_mm_s, angle / turn_deg_s, 0.2)
        slerp = Slerp([0.0, 1.0], Rotation.concatenate([r0, r1]))
        steps = int(np.ceil(duration / self.period_s))
        for k in range(1, steps + 1):
            s = k / steps
            s = 3 * s * s - 2 * s**3  # smooth start and stop
            pose = np.concatenate([(p0 + s * (p1 - p0)) / 1000.0, slerp([s]).as_rotvec()[0]])
            t = time.monotonic()
            self.robot.servo_l(pose, self.period_s)
            self.tick()
            if (state := self.robot.read()).stopped:
                raise ProcedureError(f"the robot stopped during a procedure move: {self._why_stopped(state)}")
            time.sleep(max(0.0, self.period_s - (time.monotonic() - t)))
        self.robot.hold()
        self.wait(0.3)

    def _why_stopped(self, state: RobotState) -> str:
        """The robot's safety status and the firmware's last safety state: which layer stopped it, and why."""
        st = self.link.latest("SafetyState")
        fw = (f"firmware {st.signals['State']} ({st.signals['Reason']}), run permit {st.signals['RunPermit']}"
              if st else "no safety state from the firmware")  # fmt: skip
        return f"robot {describe_safety(state.safety_bits)}; {fw}"

    def mean_pose(self, tool: str, seconds: float = 0.5) -> np.ndarray:
        """Average of a tool's tracked poses over a short dwell (position mean, rotation mean)."""
        self.frames.clear()
        self.wait(seconds)
        poses = [f.poses[tool] for f in self.frames if f.poses.get(tool) is not None]
        if len(poses) < 3:
            raise ProcedureError(f"the tracker saw {tool!r} in only {len(poses)} frames of {seconds} s")
        out = np.eye(4)
        out[:3, 3] = np.mean([p[:3, 3] for p in poses], axis=0)
        out[:3, :3] = Rotation.from_matrix([p[:3, :3] for p in poses]).mean().as_matrix()
        return out
