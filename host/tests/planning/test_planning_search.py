"""A* (paper 2, eqs. 2-7) against independent shortest-path solvers, and the widest-path bottleneck."""

from __future__ import annotations

import itertools

import dijkstra3d
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from raess.planning import search
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from skimage.graph import MCP_Geometric

OFFSETS = [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)]


@st.composite
def grids(draw, max_side: int = 12):
    shape = tuple(draw(st.integers(2, max_side)) for _ in range(3))
    spacing = tuple(draw(st.floats(0.3, 3.0)) for _ in range(3))
    density = draw(st.floats(0.0, 0.45))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    free = rng.random(shape) >= density
    cells = np.argwhere(free)
    if len(cells) < 2:
        free[0, 0, 0] = free[-1, -1, -1] = True
        cells = np.argwhere(free)
    i, j = rng.choice(len(cells), 2, replace=False)
    return free, spacing, tuple(map(int, cells[i])), tuple(map(int, cells[j]))


def mcp_distance(free: np.ndarray, spacing, start) -> np.ndarray:
    m = MCP_Geometric(np.where(free, 1.0, np.inf), sampling=spacing, fully_connected=True)
    cum, _ = m.find_costs([start])
    return cum


def check_path(path: np.ndarray, ok: np.ndarray, start, target) -> None:
    assert tuple(path[0]) == start and tuple(path[-1]) == target
    steps = np.abs(np.diff(path, axis=0))
    assert steps.max(initial=1) == 1 and steps.sum(axis=1).min(initial=1) >= 1, "not 26-neighbour steps"
    assert ok[tuple(path.T)].all(), "the path enters a blocked voxel"


@pytest.mark.timeout(120)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(grids())
def test_astar_length_is_optimal_on_random_anisotropic_grids(case) -> None:
    free, spacing, s, t = case
    res = search.astar_mask(free, spacing, s, t)
    cum = mcp_distance(free, spacing, s)
    if not np.isfinite(cum[t]):
        assert not res.found
        return
    assert res.found
    check_path(res.path_zyx, free, s, t)
    assert res.length_mm == pytest.approx(cum[t], rel=1e-9, abs=1e-9)
    assert res.cost == pytest.approx(res.length_mm, rel=1e-12)
    edf = dijkstra3d.euclidean_distance_field(free, s, anisotropy=spacing)
    assert res.length_mm == pytest.approx(float(edf[t]), rel=1e-5)  # dijkstra3d answers in float32


@pytest.mark.timeout(60)
@settings(max_examples=60, deadline=None)
@given(grids(max_side=10))
def test_heuristic_never_overestimates(case) -> None:
    free, spacing, _, t = case
    true = mcp_distance(free, spacing, t)  # distance of every voxel to the target
    for n in np.argwhere(np.isfinite(true)):
        h = search.heuristic(tuple(n), t, spacing)
        assert h == pytest.approx(float(np.linalg.norm((n - np.array(t)) * spacing)), rel=1e-12)  # eq. 6
        assert h <= true[tuple(n)] + 1e-9


def reference_graph(c: np.ndarray, spacing, radius: float, weight: float, margin: float):
    """The search's graph built explicitly: edge-checked steps with the clearance cost (grid_search.hpp)."""
    shape = c.shape
    rows, cols, cost, width = [], [], [], []
    for z, y, x in np.argwhere(c > 0):
        for d in OFFSETS:
            n = (z + d[0], y + d[1], x + d[2])
            if not all(0 <= n[k] < shape[k] for k in range(3)) or c[n] <= 0:
                continue
            length = float(np.linalg.norm(np.array(d) * spacing))
            m = float(min(c[z, y, x], c[n]))
            rows.append(np.ravel_multi_index((z, y, x), shape))
            cols.append(np.ravel_multi_index(n, shape))
            w2 = m * m - 0.25 * length * length
            width.append(np.sqrt(w2) if w2 > 0 else 0.0)
            passable = c[z, y, x] >= radius and c[n] >= radius and m * m >= radius**2 + 0.25 * length**2
            k = min(1.0, max(0.0, 1.0 - (m - radius) / margin))
            cost.append(length * (1 + weight * k) if passable else np.inf)
    return np.array(rows), np.array(cols), np.array(cost), np.array(width)


@pytest.mark.timeout(120)
@settings(max_examples=40, deadline=None)
@given(grids(max_side=8), st.floats(0.0, 1.5), st.sampled_from([0.0, 0.5, 3.0]))
def test_clearance_search_is_optimal_with_edge_check_and_cost(case, radius, weight) -> None:
    free, spacing, s, t = case
    c = ndimage.distance_transform_edt(free, sampling=spacing).astype(np.float32)
    rows, cols, cost, _ = reference_graph(c, spacing, radius, weight, 2.0)
    n = c.size
    keep = np.isfinite(cost)
    g = coo_matrix((cost[keep], (rows[keep], cols[keep])), shape=(n, n)).tocsr()
    ref = dijkstra(g, indices=np.ravel_multi_index(s, c.shape))[np.ravel_multi_index(t, c.shape)]
    if c[s] < radius or c[t] < radius:
        ref = np.inf
    res = search.astar_clearance(c, spacing, s, t, radius, edge_check=True, cost_weight=weight, cost_margin_mm=2.0)
    assert res.found == bool(np.isfinite(ref))
    if res.found:
        assert res.cost == pytest.approx(ref, rel=1e-9, abs=1e-9)
        check_path(res.path_zyx, c >= radius, s, t)
        if weight == 0.0:
            assert res.length_mm == pytest.approx(ref, rel=1e-9, abs=1e-9)


@pytest.mark.timeout(120)
@settings(max_examples=40, deadline=None)
@given(grids(max_side=8))
def test_widest_path_is_the_bottleneck(case) -> None:
    free, spacing, s, t = case
    c = ndimage.distance_transform_edt(free, sampling=spacing).astype(np.float32)
    b = search.widest_path(c, spacing, s, t)
    rows, cols, _, width = reference_graph(c, spacing, 0.0, 0.0, 1.0)
    cap = min(float(c[s]), float(c[t]))

    def connected(w: float) -> bool:
        keep = width >= w
        g = coo_matrix((np.ones(keep.sum()), (rows[keep], cols[keep])), shape=(c.size, c.size))
        _, lab = connected_components(g, directed=False)
        return bool(lab[np.ravel_multi_index(s, c.shape)] == lab[np.ravel_multi_index(t, c.shape)])

    cands = sorted({float(w) for w in width if 0 < w <= cap}, reverse=True)
    best = next((w for w in cands if connected(w)), 0.0) if s != t else cap
    assert b.connected == (best > 0)
    if b.connected:
        assert b.radius_mm == pytest.approx(best, rel=1e-6)
        # and the search agrees: a scope just narrower passes, just wider does not
        assert search.astar_clearance(c, spacing, s, t, b.radius_mm * (1 - 1e-5)).found
        assert not search.astar_clearance(c, spacing, s, t, b.radius_mm * (1 + 1e-5)).found
