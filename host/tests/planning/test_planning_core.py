"""The compiled search core is the one in use, releases the GIL, and rejects bad input clearly."""

from __future__ import annotations

import importlib.machinery
import threading
import time

import numpy as np
import pytest
from raess.planning import search


@pytest.mark.timeout(30)
def test_the_compiled_core_is_loaded() -> None:
    core = search.core
    assert core.__name__ == "raess.planning._grid_search"
    assert core.BACKEND == "c++"
    assert core.__file__.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES)), core.__file__
    for fn in (core.astar_mask, core.astar_clearance, core.widest_clearance):
        assert type(fn).__name__ == "nb_func", f"{fn} is not a compiled nanobind function"


def maze(n: int) -> tuple[np.ndarray, tuple[int, int, int], tuple[int, int, int]]:
    """Walls across z with holes at alternating corners: the search must sweep most of the volume."""
    free = np.ones((n, n, n), np.uint8)
    for k, z in enumerate(range(4, n - 4, 8)):
        free[z] = 0
        hole = (slice(0, 2), slice(0, 2)) if k % 2 else (slice(n - 2, n), slice(n - 2, n))
        free[z][hole] = 1
    return free, (0, n // 2, n // 2), (n - 1, n // 2, n // 2)


@pytest.mark.timeout(60)
def test_another_thread_runs_while_a_search_runs() -> None:
    free, s, t = maze(96)
    result: list[search.SearchResult] = []
    th = threading.Thread(target=lambda: result.append(search.astar_mask(free, (1.0, 1.0, 1.0), s, t)))
    ticks = 0
    t0 = time.perf_counter()
    th.start()
    while th.is_alive():
        ticks += 1
        time.sleep(0.001)
    dt = time.perf_counter() - t0
    th.join()
    assert result and result[0].found
    assert dt > 0.1, f"search too short ({dt:.3f} s) to show the GIL is released"
    # with the GIL held for the whole search this loop would run about once
    assert ticks >= 0.3 * dt / 0.0011, f"main thread ran {ticks} times in {dt:.2f} s"


@pytest.mark.timeout(30)
def test_bad_input_is_rejected_clearly() -> None:
    c = np.ones((4, 4, 4), np.float32)
    with pytest.raises(IndexError, match=r"start voxel .* outside the volume"):
        search.core.astar_clearance(c, (1.0, 1.0, 1.0), (4, 0, 0), (0, 0, 0), 0.5, True, 0.0, 1.0)
    with pytest.raises(ValueError, match="spacing"):
        search.core.astar_mask(np.ones((4, 4, 4), np.uint8), (1.0, 0.0, 1.0), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="cost_weight"):
        search.core.astar_clearance(c, (1.0, 1.0, 1.0), (0, 0, 0), (1, 1, 1), 0.5, True, -1.0, 1.0)
    with pytest.raises(TypeError):  # float64 is not silently converted (noconvert): no hidden copy
        search.core.astar_clearance(c.astype(np.float64), (1.0, 1.0, 1.0), (0, 0, 0), (1, 1, 1), 0.5, True, 0.0, 1.0)


@pytest.mark.timeout(30)
def test_memory_grows_with_the_region_searched_not_the_volume() -> None:
    free = np.zeros((200, 200, 200), np.uint8)
    free[100, 100, 10:190] = 1  # a thin straight tube in a large volume
    r = search.astar_mask(free, (1.0, 1.0, 1.0), (100, 100, 10), (100, 100, 189))
    assert r.found and r.length_mm == pytest.approx(179.0)
    assert r.peak_bytes < 2_000_000, r.peak_bytes  # the volume has 8e6 voxels
