"""Surgeon instrument motion: scripted trajectories plus physiological tremor.

Trajectories are piecewise minimum-jerk segments between waypoints (Flash & Hogan 1985: the smooth
profile of voluntary hand movements), so velocity and acceleration are continuous and known analytically
for the IMU model. Tremor is physiological hand tremor, 8-12 Hz with 0.1-0.5 mm amplitude (the task text),
modelled as a sum of a few sinusoids with random frequencies in the band and random phases per axis.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Waypoint:
    t: float  # s, time at which the hand reaches p
    p: tuple[float, float, float]  # mm, instrument tip in world coordinates


def _minjerk(s: np.ndarray | float) -> tuple[float, float, float]:
    """Position, velocity and acceleration shape of a minimum-jerk segment for s in [0, 1]."""
    s = float(np.clip(s, 0.0, 1.0))
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4, 60 * s - 180 * s**2 + 120 * s**3)


@dataclass
class Tremor:
    amplitude_mm: float = 0.3
    band_hz: tuple[float, float] = (8.0, 12.0)
    components: int = 3
    seed: int = 1
    _f: np.ndarray = field(init=False, repr=False)
    _phase: np.ndarray = field(init=False, repr=False)
    _amp: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        self._f = rng.uniform(*self.band_hz, size=(3, self.components))
        self._phase = rng.uniform(0, 2 * np.pi, size=(3, self.components))
        # split the amplitude so the sum peaks near amplitude_mm
        self._amp = np.full((3, self.components), self.amplitude_mm / self.components)

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Displacement (mm), velocity (mm/s), acceleration (mm/s^2) at time t."""
        w = 2 * np.pi * self._f
        arg = w * t + self._phase
        p = (self._amp * np.sin(arg)).sum(axis=1)
        v = (self._amp * w * np.cos(arg)).sum(axis=1)
        a = (-self._amp * w**2 * np.sin(arg)).sum(axis=1)
        return p, v, a


@dataclass
class HandTrajectory:
    """The instrument tip's path: waypoints joined by minimum-jerk segments, held after the last one."""

    waypoints: list[Waypoint]
    tremor: Tremor | None = None

    def __post_init__(self) -> None:
        if not self.waypoints:
            raise ValueError("a trajectory needs at least one waypoint")
        ts = [w.t for w in self.waypoints]
        if any(b <= a for a, b in itertools.pairwise(ts)):
            raise ValueError(f"waypoint times must increase: {ts}")

    @property
    def duration(self) -> float:
        return self.waypoints[-1].t

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tip position (mm), velocity (mm/s), acceleration (mm/s^2) at time t."""
        wps = self.waypoints
        if t <= wps[0].t:
            p, v, a = np.array(wps[0].p, float), np.zeros(3), np.zeros(3)
        elif t >= wps[-1].t:
            p, v, a = np.array(wps[-1].p, float), np.zeros(3), np.zeros(3)
        else:
            i = next(k for k in range(len(wps) - 1) if wps[k].t <= t < wps[k + 1].t)
            w0, w1 = wps[i], wps[i + 1]
            d = w1.t - w0.t
            sp, sv, sa = _minjerk((t - w0.t) / d)
            delta = np.array(w1.p, float) - np.array(w0.p, float)
            p = np.array(w0.p, float) + sp * delta
            v = sv / d * delta
            a = sa / d**2 * delta
        if self.tremor:
            tp, tv, ta = self.tremor.sample(t)
            p, v, a = p + tp, v + tv, a + ta
        return p, v, a
