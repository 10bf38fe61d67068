"""The whole planning pipeline of paper 2 (III.A-B): CT -> grid (eq. 1) -> clearance -> A* (eqs. 2-7) ->
Savitzky-Golay smoothing (eqs. 8-14) -> bounding-sphere collision check (eqs. 15-21).

:func:`plan` returns a :class:`Plan` or raises :class:`PlanningError` with a reason a surgeon can act on:
the start or target outside the CT or inside tissue, not connected through the airway, or too narrow for
the scope — then with the widest scope that can pass between them and where the passage is narrowest.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from raess.planning import search
from raess.planning.clearance import clearance_field
from raess.planning.collision import CollisionReport, TissueMap, bounding_sphere_check, certify_segments
from raess.planning.grid import DEFAULT_THRESHOLD_HU, Grid, build_grid
from raess.planning.smoothing import ORDER, WINDOW, smooth_and_repair
from raess.planning.volume import Volume, xyz_to_zyx

DEFAULT_COST_MARGIN_MM = 2.0


@dataclass(frozen=True)
class PlanOptions:
    scope_diameter_mm: float
    threshold_hu: float = DEFAULT_THRESHOLD_HU
    cost_weight: float = 0.0  # clearance cost weight w (0: shortest path)
    cost_margin_mm: float = DEFAULT_COST_MARGIN_MM
    window: int = WINDOW
    order: int = ORDER

    def __post_init__(self) -> None:
        if not (np.isfinite(self.scope_diameter_mm) and self.scope_diameter_mm > 0):
            raise ValueError(f"scope diameter must be > 0 mm, got {self.scope_diameter_mm}")
        if self.cost_weight < 0:
            raise ValueError(f"clearance cost weight must be >= 0, got {self.cost_weight}")

    @property
    def radius_mm(self) -> float:
        return self.scope_diameter_mm / 2.0


@dataclass(frozen=True)
class Narrowest:
    """The bottleneck between start and target: the widest scope that passes, and where it is tightest."""

    widest_diameter_mm: float
    voxel_xyz: tuple[int, int, int]
    mm: tuple[float, float, float]
    clearance_mm: float

    def describe(self) -> str:
        v, m = self.voxel_xyz, self.mm
        return (
            f"the widest scope that can pass is {self.widest_diameter_mm:.2f} mm; the passage is narrowest at "
            f"voxel (x, y, z) = ({v[0]}, {v[1]}, {v[2]}), ({m[0]:.1f}, {m[1]:.1f}, {m[2]:.1f}) mm, "
            f"clearance {self.clearance_mm:.2f} mm"
        )


class PlanningError(ValueError):
    """No path; ``reason`` is one of: outside, start-in-tissue, target-in-tissue, not-connected, too-narrow."""

    def __init__(self, reason: str, message: str, narrowest: Narrowest | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.narrowest = narrowest


@dataclass
class Plan:
    volume: Volume
    grid: Grid
    clearance: np.ndarray  # [z, y, x] float32 mm
    options: PlanOptions
    start_xyz: tuple[int, int, int]
    target_xyz: tuple[int, int, int]
    search: search.SearchResult
    raw_mm: np.ndarray  # (N, 3) the A* path in CT mm (x, y, z)
    path_mm: np.ndarray  # (N, 3) the smoothed, collision-checked path (the output)
    restored_points: int  # raw points put back where the smoothed path collided
    clearance_along_mm: np.ndarray  # (N,) distance of each output point to the nearest tissue voxel centre
    check: CollisionReport  # the paper's bounding-sphere check of the output path
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def raw_voxels_xyz(self) -> np.ndarray:
        return self.search.path_zyx[:, ::-1].copy()

    @property
    def path_voxels_xyz(self) -> np.ndarray:
        return self.volume.mm_to_voxel(self.path_mm)

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(np.diff(self.path_mm, axis=0), axis=1).sum()) if len(self.path_mm) > 1 else 0.0

    @property
    def min_clearance_mm(self) -> float:
        return float(self.clearance_along_mm.min()) if len(self.clearance_along_mm) else float("nan")


def narrowest_between(
    volume: Volume, clearance: np.ndarray, start_zyx: tuple[int, int, int], target_zyx: tuple[int, int, int]
) -> Narrowest | None:
    """The bottleneck of the airway between two voxels (None if they are not connected)."""
    b = search.widest_path(clearance, volume.spacing_zyx, start_zyx, target_zyx, edge_check=True)
    if not b.connected or b.narrowest_zyx is None:
        return None
    vxyz = tuple(int(v) for v in b.narrowest_zyx[::-1])
    mm = tuple(float(v) for v in volume.voxel_to_mm(np.array(vxyz)))
    return Narrowest(b.diameter_mm, vxyz, mm, b.narrowest_clearance_mm)  # type: ignore[arg-type]


def _check_point(volume: Volume, grid_free: np.ndarray, what: str, ijk: tuple[int, int, int], thr: float) -> None:
    if not volume.contains_voxel(np.array(ijk)):
        raise PlanningError("outside", f"the {what} voxel (x, y, z) = {ijk} is outside the CT {volume.shape_xyz}")
    if not grid_free[xyz_to_zyx(ijk)]:
        hu = float(volume.hu[xyz_to_zyx(ijk)])
        raise PlanningError(
            f"{what}-in-tissue", f"the {what} voxel (x, y, z) = {ijk} is inside tissue ({hu:.0f} HU >= {thr:g} HU)"
        )


def plan(
    volume: Volume,
    start_xyz: tuple[int, int, int],
    target_xyz: tuple[int, int, int],
    options: PlanOptions,
    progress: Callable[[str], None] | None = None,
) -> Plan:
    """Plan an endoscope path from ``start_xyz`` to ``target_xyz`` (voxel indices, x, y, z)."""
    import time

    step = progress or (lambda _name: None)
    t: dict[str, float] = {}
    t0 = time.perf_counter()
    start_xyz = tuple(int(v) for v in start_xyz)  # type: ignore[assignment]
    target_xyz = tuple(int(v) for v in target_xyz)  # type: ignore[assignment]
    for what, p in (("start", start_xyz), ("target", target_xyz)):
        if not volume.contains_voxel(np.array(p)):
            raise PlanningError("outside", f"the {what} voxel (x, y, z) = {p} is outside the CT {volume.shape_xyz}")
    s, g = xyz_to_zyx(start_xyz), xyz_to_zyx(target_xyz)
    step("grid (eq. 1) and airway")
    grid = build_grid(volume, s, options.threshold_hu)
    _check_point(volume, grid.free, "start", start_xyz, options.threshold_hu)
    _check_point(volume, grid.free, "target", target_xyz, options.threshold_hu)
    if not grid.airway[g]:
        raise PlanningError(
            "not-connected",
            f"the target {target_xyz} is not connected to the start {start_xyz} through air "
            f"(HU < {options.threshold_hu:g}); tissue separates them",
        )
    t["grid"] = time.perf_counter() - t0
    step("clearance field")
    t0 = time.perf_counter()
    clearance = clearance_field(grid.airway, volume.spacing_zyx)
    t["clearance"] = time.perf_counter() - t0
    step("A* search")
    R = options.radius_mm
    res = search.astar_clearance(
        clearance,
        volume.spacing_zyx,
        s,
        g,
        R,
        edge_check=True,
        cost_weight=options.cost_weight,
        cost_margin_mm=options.cost_margin_mm,
    )
    t["search"] = res.seconds
    if not res.found:
        step("bottleneck")
        t0 = time.perf_counter()
        narrow = narrowest_between(volume, clearance, s, g)
        t["bottleneck"] = time.perf_counter() - t0
        where = ""
        for what, p in (("start", s), ("target", g)):
            if clearance[p] < R:
                where += f"; the {what} itself is only {clearance[p]:.2f} mm from tissue"
        detail = "start and target are not connected"
        if narrow:
            short = options.scope_diameter_mm - narrow.widest_diameter_mm
            detail = f"{narrow.describe()} ({short:.2f} mm narrower than the scope)"
        msg = f"no path for a {options.scope_diameter_mm:g} mm scope: too narrow{where}; {detail}"
        raise PlanningError("too-narrow", msg, narrow)
    step("smoothing and collision check")
    t0 = time.perf_counter()
    tissue = TissueMap(volume, ~grid.airway)
    raw_mm = volume.voxel_to_mm(res.path_zyx[:, ::-1])
    path_mm, restored = smooth_and_repair(
        raw_mm, lambda p: certify_segments(p, tissue, R), options.window, options.order
    )
    check = bounding_sphere_check(path_mm, tissue, options.scope_diameter_mm)
    if not check.ok:  # cannot happen after certify_segments; never output a colliding path
        raise RuntimeError(f"the output path fails the bounding-sphere check at {len(check.colliding)} samples")
    reach = R + 5.0
    near = tissue.distance(path_mm, reach)
    far = clearance[tuple(np.clip(volume.mm_to_voxel(path_mm)[:, ::-1], 0, np.array(clearance.shape) - 1).T)]
    along = np.where(np.isfinite(near), near, np.maximum(far, reach))
    t["smoothing"] = time.perf_counter() - t0
    return Plan(
        volume, grid, clearance, options, start_xyz, target_xyz, res, raw_mm, path_mm, restored, along, check, t
    )
