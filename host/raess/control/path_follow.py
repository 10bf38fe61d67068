"""Driving the endoscope tip along a planned path (paper 2, Section II: the C->D stage inside the nose).

:class:`PathFollower` is a :class:`raess.control.loop.TargetPolicy`: while a path is loaded the control loop
asks it, instead of the instrument-following policy, where to go. Everything else stays the loop's: the
left pedal is the dead-man (the loop only asks while it is held; released, it holds, and the path's
progress is kept), the allowed speed is the minimum over the fixtures (hyperboloid, force, and the CT
fixture guarding the path), and beyond a constraint's k_2 the loop removes the motion that would increase
k. The follower adds one limit of its own, the configured execution speed
(``planning.execution_speed_mm_s``), and never asks for more than the fixtures allow.

Per cycle the commanded reference ``ref`` (which the loop integrates) is projected onto the path near the
last progress s (never jumping to a far part of a path that folds back on itself), and the velocity is
the one that puts the reference at the path point ``min(v, allowed) * T`` further on in one period T: the
reference runs on the path, off-path errors are corrected at once, and the progress cannot run ahead of a
robot that the fixtures slow down. The path is preceded by a straight approach from where the tip was
when the path was loaded to the plan's first point C (paper 2 Fig. 1's B->C, here a line).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DONE_TOL_MM = 0.3
BACK_WINDOW_MM = 3.0
AHEAD_WINDOW_MM = 10.0


@dataclass
class PathFollower:
    path_mm: np.ndarray  # (N, 3) robot frame: the approach start, then the plan's points
    speed_mm_s: float
    period_s: float
    approach_mm: float = 0.0  # arc length of the approach (the plan starts there)
    s_mm: float = 0.0  # progress of the commanded reference along the path
    done: bool = False
    _cum: np.ndarray = field(init=False, repr=False)
    _last_target: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.path_mm, float)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-9])
        self.path_mm = p[keep]
        if len(self.path_mm) < 2:
            raise ValueError("a path needs two distinct points")
        if not (np.isfinite(self.speed_mm_s) and self.speed_mm_s > 0):
            raise ValueError(f"execution speed must be > 0, got {self.speed_mm_s}")
        self._cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.path_mm, axis=0), axis=1))])

    @classmethod
    def with_approach(cls, tip_mm: np.ndarray, plan_robot_mm: np.ndarray, speed: float, period: float) -> PathFollower:
        path = np.vstack([np.asarray(tip_mm, float)[None], plan_robot_mm])
        return cls(path, speed, period, approach_mm=float(np.linalg.norm(plan_robot_mm[0] - tip_mm)))

    @property
    def length_mm(self) -> float:
        return float(self._cum[-1])

    def point_at(self, s: float) -> np.ndarray:
        s = float(np.clip(s, 0.0, self._cum[-1]))
        i = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self.path_mm) - 2))
        seg = self._cum[i + 1] - self._cum[i]
        t = 0.0 if seg <= 0 else (s - self._cum[i]) / seg
        return self.path_mm[i] + t * (self.path_mm[i + 1] - self.path_mm[i])

    def project(self, p: np.ndarray, around_s: float | None = None) -> tuple[float, float]:
        """(arc length, distance) of the closest path point to p, searched near ``around_s``."""
        a, b = self.path_mm[:-1], self.path_mm[1:]
        lo, hi = 0, len(a)
        if around_s is not None:
            lo = max(0, int(np.searchsorted(self._cum, around_s - BACK_WINDOW_MM, side="right")) - 1)
            hi = min(len(a), int(np.searchsorted(self._cum, around_s + AHEAD_WINDOW_MM, side="left")) + 1)
        a, b = a[lo:hi], b[lo:hi]
        d = b - a
        L2 = np.einsum("ij,ij->i", d, d)
        t = np.clip(np.einsum("ij,ij->i", np.asarray(p) - a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        q = a + t[:, None] * d
        dist = np.linalg.norm(q - p, axis=1)
        k = int(np.argmin(dist))
        return float(self._cum[lo + k] + t[k] * np.sqrt(L2[k])), float(dist[k])

    # ---- the TargetPolicy interface ----------------------------------------------------------------
    def target(self, instrument_mm: np.ndarray, instrument_axis: np.ndarray, tip_mm: np.ndarray) -> np.ndarray:
        """The path point ahead of the progress (the instrument is not followed while a path is loaded)."""
        del instrument_mm, instrument_axis
        if not self.done and self.s_mm >= self.length_mm - 1e-6:
            self.done = float(np.linalg.norm(np.asarray(tip_mm) - self.path_mm[-1])) <= DONE_TOL_MM
        self._last_target = self.point_at(self.s_mm + self.speed_mm_s * self.period_s)
        return self._last_target

    def velocity(self, error_mm: np.ndarray, allowed_mm_s: float) -> np.ndarray:
        """Velocity that keeps the reference on the path, at min(execution speed, allowed) (see module doc)."""
        if self._last_target is None:
            return np.zeros(3)
        ref = self._last_target - np.asarray(error_mm, float)
        s, _dist = self.project(ref, self.s_mm)
        self.s_mm = s
        speed = max(0.0, min(self.speed_mm_s, float(allowed_mm_s)))
        nxt = self.point_at(s + speed * self.period_s)
        v = (nxt - ref) / self.period_s
        n = float(np.linalg.norm(v))
        return v * (speed / n) if n > speed else v

    def status(self) -> dict[str, float | bool]:
        plan_len = self.length_mm - self.approach_mm
        return {"progress_mm": round(max(0.0, self.s_mm - self.approach_mm), 2), "length_mm": round(plan_len, 2),
                "approach_mm": round(self.approach_mm, 2), "in_approach": self.s_mm < self.approach_mm,
                "done": self.done, "speed_mm_s": self.speed_mm_s}  # fmt: skip
