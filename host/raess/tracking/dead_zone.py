"""The "band-pass" dead zone on the instrument's motion (paper 1 Section III.B).

Paper: with ``D_I,t = ||P_I,t - P_I,t-1||``, "if eps_DL < D_I,t < eps_DH, the robot will continue its
tracking motion; otherwise, it will hover at P_I,t-1". Our reading (docs/paper-notes.md): P_I,t-1 is the
last position that was *tracked* (the hover point), not the previous sample -- otherwise any hand motion
slower than eps_DL per sample (0.5 mm at 20 Hz = 10 mm/s) would never be followed. A displacement of
eps_DH or more (a jump: tracker outlier, marker swap) is held until the instrument comes back within
eps_DH of the hover point or tracking is re-engaged (:meth:`BandPassGate.reset`, e.g. on the pedal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from raess.geometry import finite3, norm3


class Decision(StrEnum):
    TRACK = "track"
    HOVER_TREMOR = "hover-tremor"  # D <= eps_DL
    HOVER_JUMP = "hover-jump"  # D >= eps_DH


def band_pass(displacement_mm: float, low_mm: float, high_mm: float) -> Decision:
    """eps_DL < D < eps_DH -> track, else hover."""
    if not (math.isfinite(low_mm) and math.isfinite(high_mm) and 0 <= low_mm < high_mm):
        raise ValueError(f"dead zone: need 0 <= eps_DL < eps_DH, got {low_mm}, {high_mm}")
    if math.isnan(displacement_mm) or displacement_mm < 0:
        raise ValueError(f"dead zone: displacement must be >= 0, got {displacement_mm}")
    if displacement_mm <= low_mm:
        return Decision.HOVER_TREMOR
    if displacement_mm >= high_mm:
        return Decision.HOVER_JUMP
    return Decision.TRACK


@dataclass
class BandPassGate:
    """Which instrument position to track: the new one, or the held one."""

    low_mm: float
    high_mm: float
    held_mm: np.ndarray | None = field(default=None)

    @classmethod
    def from_config(cls, tracking_cfg: Any) -> BandPassGate:
        return cls(float(tracking_cfg["dead_zone_low_mm"]), float(tracking_cfg["dead_zone_high_mm"]))

    def reset(self, position_mm: Any = None) -> None:
        """Forget (or set) the hover point, e.g. when tracking is (re-)engaged."""
        self.held_mm = None if position_mm is None else np.asarray(position_mm, float).reshape(3).copy()

    def step(self, position_mm: Any) -> tuple[Decision, np.ndarray]:
        """(decision, the instrument position to track) for a new sample."""
        p = np.asarray(position_mm, float).reshape(-1)
        if p.shape != (3,) or not finite3(p):
            raise ValueError(f"dead zone: position must be a finite 3-vector, got {np.asarray(position_mm).tolist()}")
        if self.held_mm is None:
            self.held_mm = p.copy()
            return Decision.TRACK, p.copy()
        d = band_pass(norm3(p - self.held_mm), self.low_mm, self.high_mm)
        if d is Decision.TRACK:
            self.held_mm = p.copy()
        return d, self.held_mm.copy()
