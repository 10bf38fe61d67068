"""The follow policy the control loop runs: dead zone -> Table 3 target -> approach law (paper 1 Sec. III).

Per cycle: the fused instrument estimate passes the band-pass dead zone (tremor below eps_DL and jumps
above eps_DH are not followed: the tracked point holds), the endoscope target for the active strategy is
placed on the sphere of radius D_IE at angle theta_IE around the instrument tip (azimuth: the scope keeps
its side of the instrument, docs/paper-notes.md T1), and the piecewise-exponential approach law turns the
error into a velocity capped at the fixtures' allowed speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from raess.tracking.approach import ApproachLaw, approach_velocity
from raess.tracking.dead_zone import BandPassGate
from raess.tracking.target import (
    Strategy,
    TargetError,
    hold_azimuth_reference,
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
    last_target: np.ndarray | None = None

    def set_strategy(self, d_ie_mm: float, theta_ie_deg: float) -> None:
        self.strategy = Strategy(d_ie_mm, theta_ie_deg)

    def strategy_dict(self) -> dict[str, float]:
        return {"d_ie_mm": self.strategy.d_ie_mm, "theta_ie_deg": self.strategy.theta_ie_deg}

    def target(self, instrument_mm: np.ndarray, instrument_axis: np.ndarray, tip_mm: np.ndarray) -> np.ndarray | None:
        _decision, tracked = self.gate.step(instrument_mm)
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
        return approach_velocity(error_mm, self.period_s, allowed_mm_s, self.law)
