"""The path search (paper 2, III.B.1-2) in the compiled core ``raess.planning._grid_search`` (C++17/Eigen).

A* with f(n) = g(n) + h(n) (eq. 2) over the 26-neighbourhood; step costs are the step lengths with the
voxel spacing (eq. 6 applied to one step) and h is the Euclidean distance to the target scaled by the
spacing (eqs. 6-7), so the path found is optimal in length. With a scope radius R a voxel is passable
only where its clearance is >= R and, with ``edge_check``, each straight step keeps R from every tissue
voxel centre along its whole length (min(c_a, c_b)^2 >= R^2 + L^2/4, see grid_search.hpp), which is what
makes the raw path pass the bounding-sphere check (eqs. 15-21) everywhere, not only at voxel centres.

The optional clearance cost multiplies a step's length by 1 + w * max(0, 1 - (c - R)/margin) (>= 1), so
the Euclidean h still never overestimates and the path is optimal in that cost. The search releases the
GIL. There is no pure-Python fallback: importing this module fails if the extension is not built.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from raess.planning import _grid_search as core

Zyx = tuple[int, int, int]


@dataclass(frozen=True)
class SearchResult:
    found: bool
    path_zyx: np.ndarray  # (N, 3) int64 voxel indices [z, y, x], start to target
    cost: float  # g(target): the length in mm when cost_weight == 0
    length_mm: float
    expanded: int
    pushed: int
    peak_bytes: int
    seconds: float


@dataclass(frozen=True)
class Bottleneck:
    connected: bool
    radius_mm: float  # the widest tip radius that passes from start to target
    path_zyx: np.ndarray  # a widest path
    narrowest_zyx: Zyx | None  # where it is narrowest (the voxel of lower clearance on the binding step)
    narrowest_clearance_mm: float
    expanded: int
    seconds: float

    @property
    def diameter_mm(self) -> float:
        return 2.0 * self.radius_mm


def path_length(path_zyx: np.ndarray, spacing_zyx: tuple[float, float, float]) -> float:
    if len(path_zyx) < 2:
        return 0.0
    steps = np.diff(np.asarray(path_zyx, float), axis=0) * np.asarray(spacing_zyx)
    return float(np.linalg.norm(steps, axis=1).sum())


def _unflat(idx: list[int], shape: tuple[int, ...]) -> np.ndarray:
    if not idx:
        return np.zeros((0, 3), np.int64)
    return np.stack(np.unravel_index(np.asarray(idx, np.int64), shape), axis=1).astype(np.int64)


def _finish(r: dict, shape: tuple[int, ...], spacing: tuple[float, float, float], t0: float) -> SearchResult:
    path = _unflat(r["path"], shape)
    return SearchResult(
        bool(r["found"]),
        path,
        float(r["cost"]),
        path_length(path, spacing),
        int(r["expanded"]),
        int(r["pushed"]),
        int(r["peak_bytes"]),
        time.perf_counter() - t0,
    )


def astar_mask(free: np.ndarray, spacing_zyx: tuple[float, float, float], start: Zyx, target: Zyx) -> SearchResult:
    """A* on a binary grid (True/nonzero = free): the tip as a point, as in the paper's search."""
    mask = np.ascontiguousarray(free, dtype=np.uint8)
    t0 = time.perf_counter()
    r = core.astar_mask(mask, tuple(map(float, spacing_zyx)), tuple(map(int, start)), tuple(map(int, target)))
    return _finish(r, mask.shape, spacing_zyx, t0)


def astar_clearance(
    clearance: np.ndarray,
    spacing_zyx: tuple[float, float, float],
    start: Zyx,
    target: Zyx,
    radius_mm: float,
    *,
    edge_check: bool = True,
    cost_weight: float = 0.0,
    cost_margin_mm: float = 2.0,
) -> SearchResult:
    """A* where a tip of radius ``radius_mm`` fits, on a float32 clearance field (mm, 0 in tissue)."""
    c = _float32(clearance)
    t0 = time.perf_counter()
    r = core.astar_clearance(
        c,
        tuple(map(float, spacing_zyx)),
        tuple(map(int, start)),
        tuple(map(int, target)),
        float(radius_mm),
        bool(edge_check),
        float(cost_weight),
        float(cost_margin_mm),
    )
    return _finish(r, c.shape, spacing_zyx, t0)


def widest_path(
    clearance: np.ndarray, spacing_zyx: tuple[float, float, float], start: Zyx, target: Zyx, *, edge_check: bool = True
) -> Bottleneck:
    """The bottleneck: the largest tip radius for which :func:`astar_clearance` finds a path, and where the
    widest path is narrowest (maximin Dijkstra in the core)."""
    c = _float32(clearance)
    sp = tuple(map(float, spacing_zyx))
    t0 = time.perf_counter()
    r = core.widest_clearance(c, sp, tuple(map(int, start)), tuple(map(int, target)), bool(edge_check))
    dt = time.perf_counter() - t0
    path = _unflat(r["path"], c.shape)
    if not r["connected"]:
        return Bottleneck(False, 0.0, path, None, 0.0, int(r["expanded"]), dt)
    narrow: Zyx | None = None
    narrow_c = float("inf")
    if len(path):
        cs = c[tuple(path.T)]
        k = int(np.argmin(cs))
        narrow, narrow_c = tuple(int(v) for v in path[k]), float(cs[k])  # type: ignore[assignment]
    return Bottleneck(True, float(r["width"]), path, narrow, narrow_c, int(r["expanded"]), dt)


def heuristic(a: Zyx, b: Zyx, spacing_zyx: tuple[float, float, float]) -> float:
    """The core's h(n) (eq. 6) between two voxels."""
    return float(core.heuristic(tuple(map(int, a)), tuple(map(int, b)), tuple(map(float, spacing_zyx))))


def _float32(a: np.ndarray) -> np.ndarray:
    if a.dtype != np.float32 or not a.flags.c_contiguous:
        a = np.ascontiguousarray(a, dtype=np.float32)
    return a
