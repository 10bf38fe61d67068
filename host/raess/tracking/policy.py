"""The follow policy the control loop runs: dead zone -> Table 3 target -> approach law (paper 1 Sec. III).

Per cycle: the fused instrument estimate passes the band-pass dead zone (tremor below eps_DL and jumps
above eps_DH are not followed: the tracked point holds), the endoscope target for the active strategy is
placed on the sphere of radius D_IE at angle theta_IE around the instrument tip (azimuth: the scope keeps
its side of the instrument, docs/paper-notes.md T1), and the piecewise-exponential approach law turns the
error into a velocity capped at the fixtures' allowed speed.

With feed-forward (:mod:`raess.tracking.feed_forward`, docs/paper-notes.md T2): while the dead zone tracks
(it moved its hover point within ``moving_window_s``), the tracked point continues from the hover point at
the instrument's smoothed velocity -- never more than eps_DL beyond it, the dead zone's own ball -- and is
predicted ``lead_s`` ahead (servo and tracker delays); that velocity is fed forward to the approach law.
While it hovers (tremor below eps_DL, or a jump at or above eps_DH) the target is exactly the one around the
hover point and nothing is fed forward.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from raess.tracking.approach import ApproachLaw, approach_velocity
from raess.tracking.dead_zone import BandPassGate, Decision
from raess.tracking.feed_forward import FeedForward, VelocityLowPass
from raess.tracking.target import (
    Strategy,
    TargetError,
    hold_azimuth_reference,
    strategy_from_config,
    target_pose,
    toward_axis_reference,
)


@dataclass
class FollowPolicy:
    strategy: Strategy
    gate: BandPassGate
    period_s: float
    nasal_point_mm: np.ndarray
    nasal_axis: np.ndarray
    law: ApproachLaw = field(default_factory=ApproachLaw)
    feed_forward: FeedForward | None = None
    last_target: np.ndarray | None = None
    last_decision: Decision | None = None
    last_tracked: np.ndarray | None = None  # the instrument point the last target was placed around
    _lowpass: VelocityLowPass | None = field(default=None, repr=False)
    _velocity: np.ndarray | None = field(default=None, repr=False)  # smoothed instrument velocity, mm/s
    _since_track_s: float = field(default=float("inf"), repr=False)
    _ff: np.ndarray = field(default_factory=lambda: np.zeros(3), repr=False)  # fed forward this cycle

    def __post_init__(self) -> None:
        if self.feed_forward is not None:
            self._lowpass = VelocityLowPass(self.feed_forward.cutoff_hz)

    @classmethod
    def from_config(cls, cfg: Any, period_s: float, nasal_point_mm: np.ndarray, nasal_axis: np.ndarray) -> FollowPolicy:
        """The policy the host runs: config ``[tracking]`` (strategy, dead zone, tau, feed-forward) and the
        robot's servo parameters (the lead)."""
        t = cfg["tracking"]
        law = ApproachLaw(float(t.get("approach_time_constant_s", 0.1)), float(cfg["fixture"]["v0_mm_s"]))
        return cls(strategy_from_config(t), BandPassGate.from_config(t), period_s, nasal_point_mm, nasal_axis, law,
                   FeedForward.from_config(cfg))  # fmt: skip

    def set_instrument_velocity(self, velocity_mm_s: np.ndarray | None) -> None:
        """The fused estimate's velocity this cycle (None: unknown); smoothed against tremor."""
        if self._lowpass is None:
            return
        if velocity_mm_s is None:
            self._lowpass.reset()
            self._velocity = None
            return
        self._velocity = self._lowpass.step(velocity_mm_s, self.period_s)

    def reset(self) -> None:
        """Tracking (re-)engaged: forget the hover point, the smoothed velocity and what was fed forward."""
        self.gate.reset()
        self.last_target, self.last_decision, self.last_tracked = None, None, None
        self._velocity, self._since_track_s, self._ff = None, float("inf"), np.zeros(3)
        if self._lowpass is not None:
            self._lowpass.reset()

    def set_strategy(self, d_ie_mm: float, theta_ie_deg: float) -> None:
        self.strategy = Strategy(d_ie_mm, theta_ie_deg)

    def strategy_dict(self) -> dict[str, float]:
        return {"d_ie_mm": self.strategy.d_ie_mm, "theta_ie_deg": self.strategy.theta_ie_deg}

    def _tracked_point(self, instrument_mm: np.ndarray) -> np.ndarray:
        decision, held = self.gate.step(instrument_mm)
        self.last_decision = decision
        self._since_track_s = 0.0 if decision is Decision.TRACK else self._since_track_s + self.period_s
        self._ff = np.zeros(3)
        ff = self.feed_forward
        if ff is None or self._velocity is None or self._since_track_s > ff.moving_window_s:
            return held  # hover exactly at the held point
        v = self._velocity
        ahead = v * self._since_track_s  # continue the tracking motion between hover-point updates ...
        n = float(np.linalg.norm(ahead))
        if n > self.gate.low_mm:  # ... within the dead zone's ball around the hover point
            ahead *= self.gate.low_mm / n
        self._ff = v.copy()
        return held + ahead + v * ff.lead_s

    def target(self, instrument_mm: np.ndarray, instrument_axis: np.ndarray, tip_mm: np.ndarray) -> np.ndarray | None:
        tracked = self.last_tracked = self._tracked_point(instrument_mm)
        try:
            ref = hold_azimuth_reference(tracked, instrument_axis, tip_mm)
        except TargetError:
            try:
                ref = toward_axis_reference(tracked, self.nasal_point_mm, self.nasal_axis)
            except TargetError:
                return self.last_target  # no usable azimuth this cycle: keep the last target (hover)
        try:
            self.last_target = target_pose(self.strategy, tracked, instrument_axis, ref).tip_mm
        except TargetError:
            return self.last_target
        return self.last_target

    def velocity(self, error_mm: np.ndarray, allowed_mm_s: float) -> np.ndarray:
        ff = self._ff if self.feed_forward is not None else None
        return approach_velocity(error_mm, self.period_s, allowed_mm_s, self.law, ff)
