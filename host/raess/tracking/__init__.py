"""Tracking geometry (pure): the endoscope's target around the instrument tip, the approach law, the dead zone."""

from raess.tracking.approach import ApproachLaw, approach_speed, approach_velocity
from raess.tracking.dead_zone import BandPassGate, Decision, band_pass
from raess.tracking.target import (
    STRATEGIES,
    TABLE3_ANGLES_DEG,
    TABLE3_DISTANCES_MM,
    Strategy,
    TargetError,
    TrackingTarget,
    hold_azimuth_reference,
    strategy_from_config,
    target_pose,
    toward_axis_reference,
)

__all__ = [
    "STRATEGIES",
    "TABLE3_ANGLES_DEG",
    "TABLE3_DISTANCES_MM",
    "ApproachLaw",
    "BandPassGate",
    "Decision",
    "Strategy",
    "TargetError",
    "TrackingTarget",
    "approach_speed",
    "approach_velocity",
    "band_pass",
    "hold_azimuth_reference",
    "strategy_from_config",
    "target_pose",
    "toward_axis_reference",
]
