"""Automatic lens cleaning (paper 1 Sec. III.C, Algorithm 2's eta_c; started by the right pedal).

The endoscope retracts along the fixture axis (out of the nose, the direction the hyperboloid allows
most freely), waits at the cleaning position for the irrigation, and returns to where it started: three
straight segments, each inside the fixture, at a speed the fixtures may lower further.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class Phase(enum.Enum):
    RETRACT = "RETRACT"
    DWELL = "DWELL"
    RETURN = "RETURN"
    DONE = "DONE"


@dataclass
class LensCleaning:
    start_mm: np.ndarray  # tip position when cleaning began
    out_axis: np.ndarray  # unit vector out of the nose (minus the nasal axis)
    retract_mm: float = 50.0
    dwell_s: float = 2.0
    speed_mm_s: float = 10.0
    phase: Phase = Phase.RETRACT
    _dwell_left: float = field(init=False)
    _clean_mm: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.out_axis = np.asarray(self.out_axis, float) / np.linalg.norm(self.out_axis)
        self._clean_mm = np.asarray(self.start_mm, float) + self.retract_mm * self.out_axis
        self._dwell_left = self.dwell_s

    @property
    def done(self) -> bool:
        return self.phase is Phase.DONE

    def velocity(self, tip_mm: np.ndarray, dt: float, allowed_mm_s: float) -> np.ndarray:
        """Commanded tip velocity (mm/s) this cycle, never above ``allowed_mm_s``."""
        speed = min(self.speed_mm_s, allowed_mm_s)
        if self.phase is Phase.RETRACT:
            goal = self._clean_mm
        elif self.phase is Phase.RETURN:
            goal = np.asarray(self.start_mm, float)
        elif self.phase is Phase.DWELL:
            self._dwell_left -= dt
            if self._dwell_left <= 0:
                self.phase = Phase.RETURN
            return np.zeros(3)
        else:
            return np.zeros(3)
        err = goal - np.asarray(tip_mm, float)
        dist = float(np.linalg.norm(err))
        if dist < 0.2:  # arrived (within the UR's repeatability budget of a servo step)
            self.phase = Phase.DWELL if self.phase is Phase.RETRACT else Phase.DONE
            return np.zeros(3)
        step = min(speed, dist / dt) if dt > 0 else speed
        return err / dist * step
