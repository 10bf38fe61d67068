"""Commanding the endoscope's axis (paper 1 Fig. 8, Table 1 orientation constraint ``phi <= theta``).

The loop commands the scope's orientation as well as its tip (servoL with a rotation): the axis turns
towards a desired direction (looking at the instrument tip, or along the fixture axis) by the same piecewise
exponential law as the tip, with an angular speed limit that is the fixtures' allowed speed made angular
(docs/paper-notes.md F5):

    Omega_allowed = V_allowed / L

with L the endoscope's length (``[endoscope] length_mm``, flange to tip): turning about the tip at Omega
moves the flange, the robot's own end, at Omega * L -- so the orientation constraint's speed law (its own
k_1 / k_2) gives Omega_0 = V_0 / L at k <= k_1 and Omega_lim = V_lim / L at k >= k_2. Beyond k_2 only
rotation that reduces phi (and the other violated ratios) is left: the angular velocity is projected onto
the cone of the violated constraints' rotation gradients (:func:`raess.fixtures.projection.project_to_cone`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from raess.fixtures.base import EndoscopeState
from raess.fixtures.projection import project_to_cone
from raess.geometry import cross, norm3


def unit(v: Any) -> np.ndarray:
    a = np.asarray(v, float).reshape(3)
    n = norm3(a)
    if not (math.isfinite(n) and n > 1e-12):
        raise ValueError(f"orientation: need a finite non-zero 3-vector, got {a.tolist()}")
    return a / n


def rotation_between(a: Any, b: Any) -> np.ndarray:
    """The smallest rotation vector (rad) that turns unit axis a onto unit axis b."""
    a, b = unit(a), unit(b)
    c = float(np.clip(a @ b, -1.0, 1.0))
    w = cross(a, b)
    s = norm3(w)
    angle = math.atan2(s, c)
    if s < 1e-12:
        if c > 0:
            return np.zeros(3)
        perp = cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return unit(perp) * math.pi
    return w / s * angle


def clamp_to_cone(axis: Any, cone_axis: Any, max_angle_rad: float) -> np.ndarray:
    """``axis`` turned towards ``cone_axis`` until it is within ``max_angle_rad`` of it (unchanged if inside)."""
    a, n = unit(axis), unit(cone_axis)
    r = rotation_between(n, a)
    angle = norm3(r)
    if angle <= max_angle_rad:
        return a
    from raess.geometry import rotvec_to_matrix

    return rotvec_to_matrix(r * (max_angle_rad / angle)) @ n


def angular_allowed(v_allowed_mm_s: float, lever_mm: float) -> float:
    """The fixtures' allowed speed as an angular speed (rad/s): Omega = V / L."""
    if not (math.isfinite(lever_mm) and lever_mm > 0):
        raise ValueError(f"orientation: lever must be positive, got {lever_mm}")
    return max(0.0, float(v_allowed_mm_s)) / lever_mm


def angular_velocity(current_axis: Any, desired_axis: Any, dt_s: float, allowed_rad_s: float, tau_s: float,
                     tolerance_rad: float = 1e-4) -> np.ndarray:  # fmt: skip
    """The exponential approach law on the axis angle (as :func:`raess.tracking.approach.approach_speed`),
    saturated at ``allowed_rad_s``."""
    r = rotation_between(current_axis, desired_axis)
    angle = norm3(r)
    if angle <= tolerance_rad or allowed_rad_s <= 0:
        return np.zeros(3)
    speed = min(angle * -math.expm1(-dt_s / tau_s) / dt_s, allowed_rad_s)
    return r * (speed / angle)


def constrain_angular(fixture: Any, state: EndoscopeState, omega: Any, allowed_rad_s: float) -> np.ndarray:
    """Beyond k_2 only rotation that does not increase a violated ratio; never above ``allowed_rad_s``.

    ``fixture``: a :class:`raess.fixtures.hyperboloid.HyperboloidFixture` (or None: speed clip only)."""
    w = np.asarray(omega, float).reshape(3)
    if fixture is not None:
        w = project_to_cone(w, fixture.violated_rotation_gradients(state))
    n = norm3(w)
    return w * (allowed_rad_s / n) if n > allowed_rad_s else w
