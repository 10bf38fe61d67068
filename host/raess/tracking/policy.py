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

Inside the hyperboloid (``pivot``; docs/paper-notes.md F6) the policy also gives the scope's axis: the line
from the nostril centre through the tip target, so the shaft pivots in the nostril as the tip follows and the
axis-line constraint (Table 1: d_0 <= R_0) holds by construction; the loop turns the axis there at the
orientation constraint's angular speed (:mod:`raess.tracking.orientation`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from raess.fixtures.hyperboloid import HyperboloidGeometry
from raess.geometry import norm3
from raess.tracking.approach import ApproachLaw, approach_velocity
from raess.tracking.dead_zone import BandPassGate, Decision
from raess.tracking.feed_forward import FeedForward, VelocityLowPass
from raess.tracking.orientation import clamp_to_cone, unit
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
    pivot: bool = False  # command the axis through the nostril centre (the hyperboloid is active)
    fixture: HyperboloidGeometry | None = None  # with pivot: keep the target inside it (F6)
    fixture_k: float = 0.8  # ... at most at this ratio of R(z): the position constraint's k_1
    pivot_blend_mm: float = 10.0  # at shallower depths the axis blends into the nasal axis (F6)
    max_tilt_rad: float = math.radians(24.0)  # k_1 * theta of the orientation constraint: stay in its free layer

    def __post_init__(self) -> None:
        if self.feed_forward is not None:
            self._lowpass = VelocityLowPass(self.feed_forward.cutoff_hz)

    @classmethod
    def from_config(
        cls, cfg: Any, period_s: float, nasal_point_mm: np.ndarray, nasal_axis: np.ndarray,
        fixture: HyperboloidGeometry | None = None,
    ) -> FollowPolicy:  # fmt: skip
        """The policy the host runs: config ``[tracking]`` (strategy, dead zone, tau, feed-forward), the
        robot's servo parameters (the lead) and, inside a hyperboloid ``fixture``, the pivot with the
        position and orientation constraints' free layers (F6)."""
        t = cfg["tracking"]
        law = ApproachLaw(float(t.get("approach_time_constant_s", 0.1)), float(cfg["fixture"]["v0_mm_s"]))
        tilt = math.radians(float(cfg["fixture"]["asymptote_deg"])) * float(cfg["fixture"]["orientation"]["k1"])
        return cls(strategy_from_config(t), BandPassGate.from_config(t), period_s, nasal_point_mm, nasal_axis, law,
                   FeedForward.from_config(cfg), pivot=fixture is not None, max_tilt_rad=tilt, fixture=fixture,
                   fixture_k=float(cfg["fixture"]["position"]["k1"]))  # fmt: skip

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
        n = norm3(ahead)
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
            self.last_target = self._into_fixture(target_pose(self.strategy, tracked, instrument_axis, ref).tip_mm)
        except TargetError:
            return self.last_target
        return self.last_target

    def _into_fixture(self, target: np.ndarray) -> np.ndarray:
        """The Table 3 target moved radially into the hyperboloid's free layer (r <= k_1 R(z)), when pivoting
        inside it: a target beyond R(z) is one the fixture will never let the tip reach, and chasing it
        keeps the tip at k_2 where everything moves at V_lim (F6)."""
        g = self.fixture
        if not self.pivot or g is None or not g.in_scope(target):
            return target
        z = g.height(target)
        radial = target - g.center_mm - z * g.normal
        r, r_max = norm3(radial), self.fixture_k * g.radius_at(z)
        return target if r <= r_max else target - radial * (1.0 - r_max / r)

    def velocity(self, error_mm: np.ndarray, allowed_mm_s: float) -> np.ndarray:
        ff = self._ff if self.feed_forward is not None else None
        return approach_velocity(error_mm, self.period_s, allowed_mm_s, self.law, ff)

    def target_axis(self) -> np.ndarray | None:
        """The scope axis (unit, into the nose) for the current tip target, or None when not pivoting.

        Farther than ``pivot_blend_mm`` from the nostril's plane, inside the nose or in front of it, the axis
        is the line through the nostril centre and the target, pointing into the nose (d_0 = 0). Nearer the
        plane the line through the centre turns sideways (90 deg in the plane itself), so there the radial
        part fades linearly with the depth: the axis is continuous and crosses the plane no farther from the
        centre than the target is from the nasal axis. Never tilted beyond ``max_tilt_rad`` from the nasal
        axis (the orientation constraint's k_1 layer)."""
        if not self.pivot or self.last_target is None:
            return None
        n = unit(self.nasal_axis)
        d = np.asarray(self.last_target, float) - np.asarray(self.nasal_point_mm, float)
        depth = float(d @ n)
        radial = d - depth * n
        m = max(abs(depth), self.pivot_blend_mm)
        return clamp_to_cone(radial * (depth / m) + m * n, n, self.max_tilt_rad)
