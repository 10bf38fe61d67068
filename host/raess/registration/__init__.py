"""Registration: tracker -> robot (paper 1 eqs. 4-11), marker -> TCP hand-eye, and the nostril circle (eq. 1)."""

from raess.registration.chain import TrackerChain, tool_tip_and_axis
from raess.registration.circle_fit import CircleFit, CircleFitError, fit_circle
from raess.registration.hand_eye import (
    DiversityCriteria,
    DiversityReport,
    HandEyeError,
    HandEyeResult,
    calibrate_marker_to_tcp,
    plan_hand_eye_poses,
    rotation_diversity,
)
from raess.registration.paired_point import (
    RansacOptions,
    Registration,
    RegistrationError,
    register_points,
    rigid_fit,
    tre_from_fle,
)

__all__ = [
    "CircleFit",
    "CircleFitError",
    "DiversityCriteria",
    "DiversityReport",
    "HandEyeError",
    "HandEyeResult",
    "RansacOptions",
    "Registration",
    "RegistrationError",
    "TrackerChain",
    "calibrate_marker_to_tcp",
    "fit_circle",
    "plan_hand_eye_poses",
    "register_points",
    "rigid_fit",
    "rotation_diversity",
    "tool_tip_and_axis",
    "tre_from_fle",
]
