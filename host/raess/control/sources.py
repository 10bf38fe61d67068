"""Motion sources: what a procedure asks the control loop to do with the robot (``docs/control-loop.md``).

A procedure (hand-eye poses, a procedure's approach) never commands the robot itself: it installs a source
in the running loop (:meth:`raess.control.runtime.HostRuntime.move`), and the loop asks the source for the
next pose in every cycle in which the precedence lets it move (stop > hold > source; the left pedal held,
every input fresh). The loop passes the speed the fixtures allow (before the nostril is fitted, the force
layer: V_0, V_S in the slow zone, 0 at eps_H); the source never exceeds it, nor its own configured limits
(``[bringup]``). Paused or stopped, a source is re-engaged from where the robot then is, so a move resumes
towards its goal after a pause or the operator's clear, never from a stale reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from raess.geometry import matrix_to_rotvec, norm3, rotvec_to_matrix


class MotionSource(Protocol):
    name: str

    @property
    def done(self) -> bool: ...

    def engage(self, tcp_pose: np.ndarray) -> None:
        """(Re)start from the robot's pose (x, y, z m; rotation vector)."""
        ...

    def step(self, tcp_pose: np.ndarray, allowed_mm_s: float, period_s: float) -> np.ndarray | None:
        """The next pose to servo to, or None to hold (arrived)."""
        ...


class WorkspaceError(ValueError):
    """A procedure asked for a pose outside the bring-up workspace box."""


@dataclass(frozen=True)
class BringUpLimits:
    speed_mm_s: float
    turn_deg_s: float
    accel_mm_s2: float
    workspace_half_mm: float
    arrive_tol_mm: float
    settle_s: float

    @classmethod
    def from_config(cls, cfg: Any) -> BringUpLimits:
        b = cfg["bringup"]
        return cls(*(float(b[k]) for k in ("speed_mm_s", "turn_deg_s", "accel_mm_s2", "workspace_half_mm",
                                            "arrive_tol_mm", "settle_s")))  # fmt: skip


@dataclass
class Workspace:
    """The box procedure moves stay in: centred on the TCP where bring-up began (robot base frame, mm)."""

    centre_mm: np.ndarray
    half_mm: float

    def check(self, goal_mm: np.ndarray, what: str) -> None:
        off = np.abs(np.asarray(goal_mm, float) - self.centre_mm)
        if not np.all(np.isfinite(off)):
            raise WorkspaceError(f"{what}: the goal {np.asarray(goal_mm).tolist()} is not a finite position")
        if float(off.max()) > self.half_mm:
            raise WorkspaceError(
                f"{what}: the goal {np.round(goal_mm, 1).tolist()} mm is {float(off.max()):.1f} mm from the "
                f"bring-up position on one axis, outside the {self.half_mm:g} mm workspace box"
            )


def _slerp(r0: np.ndarray, r1: np.ndarray, s: float) -> np.ndarray:
    """The rotation a fraction s of the way from r0 to r1 (3x3 matrices)."""
    return r0 @ rotvec_to_matrix(s * matrix_to_rotvec(r0.T @ r1))


@dataclass
class MoveSource:
    """A straight line and a slerp to a goal pose, on a speed profile that ramps up and down at ``accel``
    and never exceeds min(the configured speed, what the fixtures allow); the rotation keeps pace with the
    translation at no more than the configured turning rate."""

    goal: np.ndarray  # 4x4, mm
    limits: BringUpLimits
    name: str = "procedure move"
    _p0: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)
    _r0: np.ndarray = field(default_factory=lambda: np.eye(3), repr=False)
    _dist: float = 0.0
    _angle: float = 0.0
    _s: float = 0.0  # progress along the line, mm (or the angle's equivalent for a pure turn)
    _v: float = 0.0
    _settle: float = 0.0
    _arrived: bool = False
    _engaged: bool = False

    def __post_init__(self) -> None:
        g = np.asarray(self.goal, float)
        if g.shape != (4, 4) or not np.all(np.isfinite(g)):
            raise ValueError(f"{self.name}: the goal must be a finite 4x4 pose")
        self.goal = g

    @property
    def done(self) -> bool:
        return self._arrived

    def engage(self, tcp_pose: np.ndarray) -> None:
        pose = np.asarray(tcp_pose, float)
        self._p0 = pose[:3] * 1000.0
        self._r0 = rotvec_to_matrix(pose[3:])
        self._dist = norm3(self.goal[:3, 3] - self._p0)
        self._angle = float(norm3(matrix_to_rotvec(self._r0.T @ self.goal[:3, :3])))
        self._s, self._v, self._settle, self._engaged = 0.0, 0.0, 0.0, True

    def _length(self) -> float:
        """The profile's length in mm: the line, or the turn made equivalent by the speed/turn ratio."""
        turn_as_mm = math.degrees(self._angle) * self.limits.speed_mm_s / self.limits.turn_deg_s
        return max(self._dist, turn_as_mm)

    def step(self, tcp_pose: np.ndarray, allowed_mm_s: float, period_s: float) -> np.ndarray | None:
        if not self._engaged:
            self.engage(tcp_pose)
        length = self._length()
        remaining = length - self._s
        if remaining <= 1e-9:
            # the reference is at the goal: wait for the servo's lag, then report arrival
            self._settle += period_s
            at = norm3(np.asarray(tcp_pose, float)[:3] * 1000.0 - self.goal[:3, 3]) <= self.limits.arrive_tol_mm
            if at or self._settle >= self.limits.settle_s:
                self._arrived = True
                return None
            return self._pose(1.0)
        # the profile's speed in mm of length: the allowed speed scaled onto the profile (a pure turn's length
        # is its equivalent), a ramp, and the braking distance left
        scale = length / self._dist if self._dist > 1e-9 else 1.0
        vmax = max(0.0, min(self.limits.speed_mm_s, float(allowed_mm_s))) * scale
        brake = math.sqrt(2.0 * self.limits.accel_mm_s2 * scale * remaining)
        self._v = min(vmax, brake, self._v + self.limits.accel_mm_s2 * scale * period_s)
        self._s = min(length, self._s + self._v * period_s)
        return self._pose(self._s / length if length > 0 else 1.0)

    def _pose(self, f: float) -> np.ndarray:
        p = self._p0 + f * (self.goal[:3, 3] - self._p0)
        r = _slerp(self._r0, self.goal[:3, :3], f)
        return np.concatenate([p / 1000.0, matrix_to_rotvec(r)])
