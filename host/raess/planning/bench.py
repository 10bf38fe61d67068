"""Planning benchmark (``make bench``): our A* core against dijkstra3d (binary_dijkstra, dijkstra with
compass=True, euclidean_distance_field) and scikit-image's MCP_Geometric on the same binary airway grid
(tip as a point, 26-neighbourhood, anisotropic spacing), on the InVesalius head CT and on the same CT
resampled to the paper's 512x512x343. Per query: time (best of the repeats), expanded nodes (ours; the
baselines do not report theirs), path length against the optimum (MCP's double-precision distance), and
the peak memory each search adds (its process's peak RSS minus the RSS at its start, measured in a fork).
"""

from __future__ import annotations

import os
import pickle
import resource
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

INV3 = Path("/usr/share/doc/invesalius-examples/examples/Cranium.inv3")
START = (149, 239, 16)  # (x, y, z) voxels, in front of the nostril
TARGETS = [(133, 149, 30), (128, 175, 40), (140, 200, 25)]  # sphenoid region, and two deeper into the cavity
PAPER_SHAPE_XYZ = (512, 512, 343)


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _hwm_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _in_fork(fn: Callable[[], Any], repeats: int) -> dict[str, Any]:
    """Run ``fn`` ``repeats`` times in a forked child: best time, its result, the RSS it added at peak."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(r)
        try:
            with open("/proc/self/clear_refs", "w") as f:  # reset the peak (VmHWM) inherited from the parent
                f.write("5")
            rss0 = _rss_bytes()
            best, out = float("inf"), None
            for _ in range(repeats):
                t0 = time.perf_counter()
                out = fn()
                best = min(best, time.perf_counter() - t0)
            peak = _hwm_bytes() - rss0
            msg = pickle.dumps({"seconds": best, "result": out, "peak_bytes": max(peak, 0)})
        except Exception as exc:  # report, never raise out of the fork
            msg = pickle.dumps({"error": f"{type(exc).__name__}: {exc}"})
        with os.fdopen(w, "wb") as f:
            f.write(msg)
        os._exit(0)
    os.close(w)
    with os.fdopen(r, "rb") as f:
        data = f.read()
    os.waitpid(pid, 0)
    return pickle.loads(data)


def _length(path: np.ndarray, spacing_zyx) -> float:
    from raess.planning.search import path_length

    return path_length(np.asarray(path), spacing_zyx)


def _nearest_airway(airway: np.ndarray, zyx: tuple[int, int, int], reach: int = 12) -> tuple[int, int, int]:
    lo = [max(0, c - reach) for c in zyx]
    box = airway[lo[0] : zyx[0] + reach + 1, lo[1] : zyx[1] + reach + 1, lo[2] : zyx[2] + reach + 1]
    cand = np.argwhere(box) + lo
    if not len(cand):
        raise ValueError(f"no airway voxel within {reach} voxels of {zyx[::-1]}")
    return tuple(int(v) for v in cand[np.argmin(np.linalg.norm(cand - zyx, axis=1))])  # type: ignore[return-value]


def _methods(airway: np.ndarray, sp, quick: bool, big: bool) -> dict[str, Callable[[Any, Any], Callable[[], Any]]]:
    import dijkstra3d
    from skimage.graph import MCP_Geometric

    from raess.planning import search

    mask = np.ascontiguousarray(airway, np.uint8)
    field = np.where(airway, np.float32(1.0), np.float32(np.inf)).astype(np.float32)

    def ours(s, t):
        def f():
            r = search.astar_mask(mask, sp, s, t)
            return {"length": r.length_mm, "expanded": r.expanded, "core_bytes": r.peak_bytes}

        return f

    def binary(s, t):
        return lambda: {"length": _length(dijkstra3d.binary_dijkstra(airway, s, t, anisotropy=sp, background_color=0,
                                                                   euclidean_metric=True), sp)}  # fmt: skip

    def compass(s, t):
        return lambda: {"length": _length(dijkstra3d.dijkstra(field, s, t, compass=True, anisotropy=sp), sp)}

    def edf(s, t):
        return lambda: {"length": float(dijkstra3d.euclidean_distance_field(airway, s, anisotropy=sp)[t])}

    def mcp(s, t):
        def f():
            m = MCP_Geometric(np.where(airway, 1.0, np.inf), sampling=sp, fully_connected=True)
            cum, _ = m.find_costs([s], [t])
            return {"length": float(cum[t])}

        return f

    methods = {"ours": ours, "binary_dijkstra": binary, "dijkstra(compass)": compass}
    if not (quick and big):
        methods |= {"euclidean_distance_field": edf, "MCP_Geometric": mcp}
    return methods


def _run_grid(label: str, airway: np.ndarray, sp, queries, quick: bool, big: bool) -> list[str]:
    spacing = tuple(round(s, 4) for s in sp[::-1])
    lines = [f"planning search, {label}: grid {airway.shape[::-1]} (x, y, z), spacing {spacing} mm"]
    repeats = 1 if quick or big else 3
    methods = _methods(airway, sp, quick, big)
    for s, t in queries:
        res = {name: _in_fork(make(s, t), repeats if name in ("ours", "binary_dijkstra", "dijkstra(compass)") else 1)
               for name, make in methods.items()}  # fmt: skip
        bad = {k: v["error"] for k, v in res.items() if "error" in v}
        if bad:
            lines.append(f"  query {s[::-1]} -> {t[::-1]}: failed: {bad}")
            continue
        ref = "MCP_Geometric" if "MCP_Geometric" in res else "dijkstra(compass)"
        opt = min(res[ref]["result"]["length"], res["ours"]["result"]["length"])
        o = res["ours"]
        lines.append(
            f"  query {s[::-1]} -> {t[::-1]}: optimum {opt:.3f} mm (from {ref}); ours {o['seconds'] * 1e3:.1f} ms, "
            f"{o['result']['expanded']} expanded, length {o['result']['length'] / opt:.9f} x optimum, "
            f"core memory {o['result']['core_bytes'] / 2**20:.1f} MiB, peak RSS +{o['peak_bytes'] / 2**20:.1f} MiB"
        )
        fastest = min((k for k in res if k != "ours"), key=lambda k: res[k]["seconds"])
        for name, r in res.items():
            if name == "ours":
                continue
            lines.append(
                f"    {name:<25} {r['seconds'] * 1e3:9.1f} ms  ours {r['seconds'] / o['seconds']:7.1f}x faster  "
                f"length {r['result']['length'] / opt:.9f} x optimum  peak RSS +{r['peak_bytes'] / 2**20:.0f} MiB"
            )
        ratio = res[fastest]["seconds"] / o["seconds"]
        lines.append(f"    => against the fastest baseline ({fastest}): ours {ratio:.1f}x faster")
    return lines


def main(quick: bool = False) -> list[str]:
    from scipy import ndimage

    from raess.planning.grid import DEFAULT_THRESHOLD_HU, airway_component, binarise
    from raess.planning.loaders import load_ct
    from raess.planning.volume import Volume

    if not INV3.exists():
        return [f"planning bench: {INV3} missing (Debian package invesalius-examples)"]
    v = load_ct(INV3)
    s = START[::-1]
    airway = airway_component(binarise(v, DEFAULT_THRESHOLD_HU), s)
    targets = [_nearest_airway(airway, t[::-1]) for t in TARGETS]
    lines = _run_grid("InVesalius CT", airway, v.spacing_zyx, [(s, t) for t in targets], quick, big=False)
    # the paper's 512x512x343 volume: the same CT resampled (trilinear)
    zoom = np.array(PAPER_SHAPE_XYZ[::-1]) / np.array(v.hu.shape)
    t0 = time.perf_counter()
    hu = ndimage.zoom(v.hu.astype(np.float32), zoom, order=1)
    big = Volume(hu, tuple(float(x) for x in np.array(v.spacing) / zoom[::-1]))
    del hu
    sb = tuple(round(c * z) for c, z in zip(s, zoom, strict=True))
    big_airway = airway_component(binarise(big, DEFAULT_THRESHOLD_HU), sb)
    del big
    prep = time.perf_counter() - t0
    bt = [_nearest_airway(big_airway, tuple(round(c * z) for c, z in zip(t, zoom, strict=True))) for t in targets]
    big_queries = [(sb, t) for t in bt[:1]]  # one query: MCP_Geometric takes minutes on 9e7 voxels
    big_sp = tuple(float(x) for x in np.array(v.spacing_zyx) / zoom)
    label = f"resampled to {PAPER_SHAPE_XYZ} (prepared in {prep:.0f} s)"
    lines += _run_grid(label, big_airway, big_sp, big_queries, quick, big=True)
    return lines


if __name__ == "__main__":
    import sys

    for line in main(quick="--quick" in sys.argv):
        print(line, flush=True)
