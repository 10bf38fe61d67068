"""Scripted surgeon instrument motions for the world (paper 1's experiments, as hand trajectories).

Positions are relative to the nostril centre O and the nasal axis n (into the nose). ``explore`` follows
paper 1's fixture experiments: reach the nostril, move inside the hyperboloid, drift towards its outer
layer, come back.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from raess_sim.world.hand import HandTrajectory, Tremor, Waypoint


def _along(o: np.ndarray, n: np.ndarray, side: np.ndarray, depth: float, lateral: float) -> tuple[float, ...]:
    return tuple(float(v) for v in o + depth * n + lateral * side)


def _frame(n: np.ndarray) -> np.ndarray:
    side = np.cross(n, [0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0.0, 0.0])
    return side / np.linalg.norm(side)


def idle(o: np.ndarray, n: np.ndarray, seed: int = 1) -> HandTrajectory:
    """The instrument rests 15 mm inside the nostril, with tremor."""
    return HandTrajectory([Waypoint(0.0, _along(o, n, _frame(n), 15.0, 0.0))], Tremor(0.3, seed=seed))


def explore(o: np.ndarray, n: np.ndarray, seed: int = 1) -> HandTrajectory:
    side = _frame(n)
    pts = [(0.0, -40.0, 0.0), (3.0, -5.0, 0.0), (6.0, 15.0, 0.0), (9.0, 25.0, 4.0), (12.0, 30.0, 9.0),
           (15.0, 25.0, 2.0), (18.0, 15.0, 0.0), (21.0, -5.0, 0.0)]  # fmt: skip
    return HandTrajectory([Waypoint(t, _along(o, n, side, d, lat)) for t, d, lat in pts], Tremor(0.3, seed=seed))


def reach_nostril(o: np.ndarray, n: np.ndarray, seed: int = 1) -> HandTrajectory:
    side = _frame(n)
    return HandTrajectory(
        [Waypoint(0.0, _along(o, n, side, -60.0, 20.0)), Waypoint(4.0, _along(o, n, side, 5.0, 0.0))],
        Tremor(0.3, seed=seed),
    )


def wander(o: np.ndarray, n: np.ndarray, seed: int = 1) -> HandTrajectory:
    """Free-space hand motion 20-45 mm in front of the nostril (paper 1 Fig. 10 / Table 4 tracking runs)."""
    side = _frame(n)
    other = np.cross(n, side)
    rng = np.random.default_rng(seed)
    pts = [Waypoint(0.0, _along(o, n, side, -35.0, 0.0))]
    for k in range(1, 13):
        p = o - rng.uniform(20.0, 45.0) * n + rng.uniform(-15, 15) * side + rng.uniform(-15, 15) * other
        pts.append(Waypoint(2.5 * k, tuple(float(v) for v in p)))
    return HandTrajectory(pts, Tremor(0.3, seed=seed))


def trace_rim(o: np.ndarray, n: np.ndarray, seed: int = 1) -> HandTrajectory:
    """The surgeon touches the nostril rim with the instrument tip, once around (key points for eq. 1)."""
    side = _frame(n)
    other = np.cross(n, side)
    r = 6.0  # the phantom's nostril radius (NasalPhantom default)
    pts = [Waypoint(0.0, _along(o, n, side, 5.0, 0.0))]
    for k in range(13):
        a = 2 * np.pi * k / 12
        p = o + r * (np.cos(a) * side + np.sin(a) * other)
        pts.append(Waypoint(1.0 + 0.4 * k, tuple(float(v) for v in p)))
    return HandTrajectory(pts, None)


SCENARIOS: dict[str, Callable[[np.ndarray, np.ndarray, int], HandTrajectory]] = {
    "idle": idle,
    "explore": explore,
    "reach-nostril": reach_nostril,
    "trace-rim": trace_rim,
    "wander": wander,
}
