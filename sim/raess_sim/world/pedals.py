"""Foot pedals with contact bounce, as the firmware's pins see them (active low, pull-up).

Mechanical switches bounce: Ganssle measured bursts from ~1.6 ms typical up to 157 ms worst case. A press
or release here starts a burst of random toggles lasting ``bounce_ms`` before the contact settles.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class BouncingSwitch:
    bounce_ms: float = 3.0
    seed: int = 7
    _pressed: bool = False
    _settle_at: float = 0.0
    _edges: list[float] = field(default_factory=list)  # toggle times of the current burst
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def set(self, pressed: bool, t: float) -> None:
        """Operator presses or releases at time t (s)."""
        if pressed == self._pressed:
            return
        self._pressed = pressed
        burst = self.bounce_ms / 1000.0
        n = int(self._rng.integers(2, 12)) * 2  # an even number of toggles: ends where it started
        self._edges = sorted(t + self._rng.uniform(0, burst, size=n))
        self._settle_at = t + burst

    def chatter(self, t: float, seconds: float, max_gap_ms: float) -> None:
        """Contact chatter without a press (fault hook: a worn or wet switch): the contact toggles for
        ``seconds`` from t with every contact shorter than ``max_gap_ms``, then rests where it was."""
        if not (0.0 < seconds <= 60.0 and 0.5 < max_gap_ms <= 1000.0):
            raise ValueError(f"chatter: seconds in (0, 60] and max_gap_ms in (0.5, 1000], got {seconds}, {max_gap_ms}")
        gaps = self._rng.uniform(0.5, max_gap_ms, size=int(seconds * 1000.0 / 0.5) + 2) / 1000.0
        edges = t + np.cumsum(gaps)
        edges = edges[edges < t + seconds]
        self._edges = sorted(edges[: len(edges) - len(edges) % 2])  # even: it ends where it started
        self._settle_at = t + seconds

    def pressed_at(self, t: float) -> bool:
        """Electrical contact at time t: the new state, flipped by every bounce edge passed so far."""
        if t >= self._settle_at or not self._edges:
            return self._pressed
        flips = sum(1 for e in self._edges if e <= t)
        # before the first edge the contact already moved (the burst starts with the change)
        return self._pressed if flips % 2 == 0 else not self._pressed

    def level_at(self, t: float) -> int:
        """Pin level: pressed pulls the pin to GND."""
        return 0 if self.pressed_at(t) else 1
