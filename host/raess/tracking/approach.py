"""The piecewise exponential approach law (paper 1 Section III: "a piecewise exponential function that allows
the end of the endoscope to dynamically follow the instruments"; the paper gives no formula).

Our law, per control period dt (docs/paper-notes.md):

* ``|e| <= tolerance``: no motion (at the target);
* otherwise the step that leaves ``e * exp(-dt / tau)`` of the error, i.e. speed ``|e| (1 - exp(-dt/tau)) / dt``
  towards the target -- exponential convergence with time constant tau, never overshooting;
* saturated at ``min(v_max, allowed)``, the allowed speed being the fixtures' (so the commanded speed never
  exceeds what the fixtures allow).

With a feed-forward velocity (the target's own velocity, from the fused instrument estimate:
:mod:`raess.tracking.feed_forward`) the command is ``v_ff + e (1 - exp(-dt/tau)) / dt``: the exponential
piece then only removes the remaining error instead of chasing a moving target (a first-order law lags a
target moving at v by v * tau). The sum is saturated as a whole at ``min(v_max, allowed)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raess.geometry import finite3, norm3


@dataclass(frozen=True)
class ApproachLaw:
    time_constant_s: float = 0.25
    v_max_mm_s: float = 20.0
    tolerance_mm: float = 0.05

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_constant_s) and self.time_constant_s > 0):
            raise ValueError(f"approach law: time_constant_s must be positive, got {self.time_constant_s}")
        if not (math.isfinite(self.v_max_mm_s) and self.v_max_mm_s >= 0):
            raise ValueError(f"approach law: v_max_mm_s must be finite and >= 0, got {self.v_max_mm_s}")
        if not (math.isfinite(self.tolerance_mm) and self.tolerance_mm >= 0):
            raise ValueError(f"approach law: tolerance_mm must be finite and >= 0, got {self.tolerance_mm}")


def approach_speed(distance_mm: float, dt_s: float, allowed_mm_s: float, law: ApproachLaw) -> float:
    """Commanded speed (mm/s) for an error of ``distance_mm``."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"approach law: dt must be positive, got {dt_s}")
    if math.isnan(allowed_mm_s) or allowed_mm_s < 0:
        raise ValueError(f"approach law: allowed speed must be >= 0, got {allowed_mm_s}")
    if not (math.isfinite(distance_mm) and distance_mm >= 0):
        raise ValueError(f"approach law: error distance must be finite and >= 0, got {distance_mm}")
    if distance_mm <= law.tolerance_mm:
        return 0.0
    exponential = distance_mm * -math.expm1(-dt_s / law.time_constant_s) / dt_s
    return min(exponential, law.v_max_mm_s, allowed_mm_s)


def approach_velocity(
    error_mm: np.ndarray,
    dt_s: float,
    allowed_mm_s: float,
    law: ApproachLaw | None = None,
    feedforward_mm_s: np.ndarray | None = None,
) -> np.ndarray:
    """Commanded velocity (mm/s) towards the target; ``error_mm`` = target - current.

    ``feedforward_mm_s``: the target's velocity, added to the exponential piece; the sum never exceeds
    ``min(v_max, allowed)``."""
    law = law or ApproachLaw()
    e = np.asarray(error_mm, float).reshape(-1)
    if e.shape != (3,) or not finite3(e):
        raise ValueError(f"approach law: error must be a finite 3-vector, got {np.asarray(error_mm).tolist()}")
    d = norm3(e)
    if feedforward_mm_s is None:
        s = approach_speed(d, dt_s, allowed_mm_s, law)
        return e * (s / d) if s > 0 else np.zeros(3)
    ff = np.asarray(feedforward_mm_s, float).reshape(-1)
    if ff.shape != (3,) or not finite3(ff):
        raise ValueError(f"approach law: feed-forward must be a finite 3-vector, got {ff.tolist()}")
    approach_speed(0.0, dt_s, allowed_mm_s, law)  # the same checks of dt and the allowed speed
    cap = min(law.v_max_mm_s, allowed_mm_s)
    fb = e * (-math.expm1(-dt_s / law.time_constant_s) / dt_s) if d > law.tolerance_mm else np.zeros(3)
    v = ff + fb
    speed = norm3(v)
    return v * (cap / speed) if speed > cap else v
