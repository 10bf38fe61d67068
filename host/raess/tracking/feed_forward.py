"""Velocity feed-forward and latency compensation for following the instrument (paper 1 Sec. III.B, Fig. 10).

The piecewise exponential approach law alone lags a target moving at v by ``v * tau``; the robot's servo
(servoL's ``lookahead_time`` smoothing and its proportional ``gain``) and the tracker pipeline add their own
delays. The field's answer (and ours, docs/paper-notes.md T2):

* **feed-forward**: the target's velocity, taken from the fused instrument estimate (20 Hz tracker + IMU,
  :mod:`raess.instrument_estimate`), is commanded directly; the exponential piece removes only what is left;
* **tremor rejection**: the estimate follows the 8-12 Hz physiological tremor (its IMU measures it), so its
  velocity passes a critically damped second-order low-pass (two first-order stages, no overshoot) before it
  is fed forward -- voluntary hand motion is below ~2 Hz;
* **latency compensation**: the target is predicted to the time the robot will be there, ``lead_s`` ahead:
  the servo's lag (``lookahead + 3 / gain`` for a ramp, the UR5 simulator's model and the documented meaning
  of the two parameters) plus the tracker's latency from measurement to the loop, minus the low-pass's own
  delay it does not cause on position.

The commanded speed is still saturated at the fixtures' allowed speed by the approach law and the loop.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from raess.geometry import finite3

DEFAULT_CUTOFF_HZ = 4.0
DEFAULT_TRACKER_LATENCY_S = 0.03


@dataclass
class VelocityLowPass:
    """Two cascaded first-order low-passes at ``cutoff_hz`` (each -3 dB there), exactly discretised."""

    cutoff_hz: float = DEFAULT_CUTOFF_HZ
    _s1: np.ndarray | None = field(default=None, repr=False)
    _s2: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ValueError(f"velocity low-pass: cutoff must be positive, got {self.cutoff_hz}")

    @property
    def delay_s(self) -> float:
        """Group delay at low frequencies (2 tau)."""
        return 2.0 / (2 * math.pi * self.cutoff_hz)

    def reset(self) -> None:
        self._s1 = self._s2 = None

    def step(self, v_mm_s: Any, dt_s: float) -> np.ndarray:
        v = np.asarray(v_mm_s, float).reshape(3)
        if not finite3(v):
            raise ValueError(f"velocity low-pass: input must be finite, got {v.tolist()}")
        if self._s1 is None or self._s2 is None:
            self._s1, self._s2 = v.copy(), v.copy()
            return v.copy()
        k = -math.expm1(-dt_s * 2 * math.pi * self.cutoff_hz)
        self._s1 = self._s1 + k * (v - self._s1)
        self._s2 = self._s2 + k * (self._s1 - self._s2)
        return self._s2.copy()


@dataclass(frozen=True)
class FeedForward:
    """How far ahead to predict the target and how to smooth the instrument's velocity."""

    lead_s: float = 0.0
    cutoff_hz: float = DEFAULT_CUTOFF_HZ
    moving_window_s: float = 0.3  # feed forward only while the dead zone has tracked within this time

    def __post_init__(self) -> None:
        for name in ("lead_s", "moving_window_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"feed-forward: {name} must be finite and >= 0, got {v}")
        if not (math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise ValueError(f"feed-forward: cutoff_hz must be positive, got {self.cutoff_hz}")

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> FeedForward:
        """From config ``[robot] servo_lookahead_s, servo_gain`` and ``[tracking] tracker_latency_s,
        velocity_cutoff_hz``: lead = servo ramp lag + tracker latency."""
        robot, tracking = cfg["robot"], cfg["tracking"]
        lag = servo_lag_s(float(robot["servo_lookahead_s"]), float(robot["servo_gain"]))
        latency = float(tracking.get("tracker_latency_s", DEFAULT_TRACKER_LATENCY_S))
        return cls(lag + latency, float(tracking.get("velocity_cutoff_hz", DEFAULT_CUTOFF_HZ)))


def servo_lag_s(lookahead_s: float, gain: float) -> float:
    """Ramp lag of servoL: the lookahead smoothing plus the proportional loop's ``3 / gain`` (both clamped to
    the ranges URScript accepts: 0.03-0.2 s, 100-2000)."""
    return min(0.2, max(0.03, lookahead_s)) + 3.0 / min(2000.0, max(100.0, gain))
