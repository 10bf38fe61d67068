"""Where the endoscope should be: a point on the sphere around the instrument tip (paper 1 Fig. 4, Table 3).

The endoscope tip E keeps distance D_IE from the instrument tip I, and its view line (E towards I) makes the
angle theta_IE with the instrument axis u (unit, from the handle towards the tip). With a unit vector w
perpendicular to u (the azimuth, see below):

    E = I + D_IE (-cos(theta_IE) u + sin(theta_IE) w),    view axis = (I - E) / D_IE

so the scope sits behind and beside the tip, looking at it. Table 3 gives the nine strategies
D_IE in {5, 10, 15} mm x theta_IE in {30, 45, 60} deg.

Azimuth (the paper does not say; docs/paper-notes.md): w is the part of a reference direction perpendicular
to u. The default reference (:func:`hold_azimuth_reference`) is the endoscope's current offset from the
instrument, so the scope keeps its side of the instrument and only follows the instrument's motion (no swing
around it); :func:`toward_axis_reference` (towards the nasal axis, the middle of the fixture) is the
alternative when the scope is on the instrument's axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from raess.geometry import cross, finite3, norm3

TABLE3_DISTANCES_MM = (5.0, 10.0, 15.0)
TABLE3_ANGLES_DEG = (30.0, 45.0, 60.0)
MIN_REFERENCE_ANGLE_DEG = 5.0  # a reference this close to the instrument axis gives no usable azimuth


class TargetError(ValueError):
    """The target cannot be computed from these inputs; the message says why."""


@dataclass(frozen=True)
class Strategy:
    d_ie_mm: float
    theta_ie_deg: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.d_ie_mm) and self.d_ie_mm > 0):
            raise TargetError(f"strategy: D_IE must be positive, got {self.d_ie_mm}")
        if not (0 <= self.theta_ie_deg <= 90):
            raise TargetError(f"strategy: theta_IE must be in [0, 90] deg, got {self.theta_ie_deg}")


STRATEGIES: tuple[Strategy, ...] = tuple(Strategy(d, a) for d in TABLE3_DISTANCES_MM for a in TABLE3_ANGLES_DEG)


def strategy_from_config(tracking_cfg: Any) -> Strategy:
    """Config ``[tracking] d_ie_mm, theta_ie_deg``."""
    return Strategy(float(tracking_cfg["d_ie_mm"]), float(tracking_cfg["theta_ie_deg"]))


@dataclass(frozen=True)
class TrackingTarget:
    tip_mm: np.ndarray  # E
    axis: np.ndarray  # unit view direction, from E towards the instrument tip
    pose: np.ndarray  # 4x4: z = axis, x = the azimuth direction made perpendicular to z, origin = E


def _vec(x: Any, name: str) -> np.ndarray:
    v = np.asarray(x, float).reshape(-1)
    if v.shape != (3,) or not finite3(v):
        raise TargetError(f"{name} must be a finite 3-vector, got {np.asarray(x).tolist()}")
    return v


def _unit(x: Any, name: str) -> np.ndarray:
    v = _vec(x, name)
    n = norm3(v)
    if n < 1e-9:
        raise TargetError(f"{name} must be non-zero")
    return v / n


def target_pose(strategy: Strategy, instrument_tip_mm: Any, instrument_axis: Any, reference_dir: Any) -> TrackingTarget:
    """The endoscope target for a Table 3 strategy (paper 1 Fig. 4)."""
    p_i = _vec(instrument_tip_mm, "instrument_tip_mm")
    u = _unit(instrument_axis, "instrument_axis")
    r = _unit(reference_dir, "reference_dir")
    w = r - (r @ u) * u
    if norm3(w) < math.sin(math.radians(MIN_REFERENCE_ANGLE_DEG)):
        raise TargetError(
            f"reference_dir is within {MIN_REFERENCE_ANGLE_DEG} deg of the instrument axis: no azimuth; "
            "use another reference (e.g. toward_axis_reference)"
        )
    w /= norm3(w)
    th = math.radians(strategy.theta_ie_deg)
    offset = strategy.d_ie_mm * (-math.cos(th) * u + math.sin(th) * w)
    E = p_i + offset
    z = -offset / strategy.d_ie_mm
    x = w - (w @ z) * z
    if norm3(x) < 1e-9:  # theta_IE = 90 deg: w is the view axis itself
        x = u - (u @ z) * z
    x /= norm3(x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, cross(z, x), z, E
    return TrackingTarget(E, z, pose)


def hold_azimuth_reference(instrument_tip_mm: Any, instrument_axis: Any, endoscope_tip_mm: Any) -> np.ndarray:
    """The endoscope's current offset from the instrument tip (keeps the scope on its side of the instrument)."""
    d = _vec(endoscope_tip_mm, "endoscope_tip_mm") - _vec(instrument_tip_mm, "instrument_tip_mm")
    u = _unit(instrument_axis, "instrument_axis")
    perp = d - (d @ u) * u
    if norm3(perp) < 1e-3:
        raise TargetError("the endoscope tip is on the instrument's axis: its azimuth is undefined")
    return perp / norm3(perp)


def toward_axis_reference(instrument_tip_mm: Any, axis_point_mm: Any, axis_dir: Any) -> np.ndarray:
    """From the instrument tip towards the nearest point of the nasal (fixture) axis."""
    p_i = _vec(instrument_tip_mm, "instrument_tip_mm")
    n = _unit(axis_dir, "axis_dir")
    q = _vec(axis_point_mm, "axis_point_mm") - p_i
    perp = q - (q @ n) * n
    if norm3(perp) < 1e-3:
        raise TargetError("the instrument tip is on the nasal axis: no direction towards it")
    return perp / norm3(perp)
