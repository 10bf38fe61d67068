"""Loading a planned path for execution (paper 2, Section II's C->D stage): read, check, register, map.

``raess plan`` writes the path in CT millimetres and voxel indices (:mod:`raess.planning.output`). Before the
robot may drive along it, :func:`prepare_path` checks everything a surgeon would want checked and refuses
with a :class:`PathLoadError` naming the problem, never moving:

* the file is unreadable, not JSON, or not a ``raess plan`` record (keys, shapes, finite numbers);
* no CT -> robot registration (the fiducial registration, :mod:`raess.procedures.ct_registration`);
* a path point outside the CT the plan names (its voxel index outside the volume);
* the path passes closer to tissue than the robot's scope radius R = D/2 (``endoscope.diameter_mm``):
  the paper's bounding-sphere test (eq. 21) on the CT, re-done here on the path sampled every 0.25 mm,
  not taken from the plan's own numbers (a plan made for a thinner scope is refused).

It then builds the CT fixture (:class:`raess.planning.ct_fixture.CTFixture`) over a crop of the CT around
the path: the clearance (distance to the nearest tissue voxel centre, paper 2 III.B.5) is exact wherever it
matters to the fixture (up to R + buffer) when the crop reaches ``R + buffer + 3 mm`` beyond the path, and
a small crop keeps the preparation short enough to run beside the control loop.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from raess.planning.clearance import clearance_field
from raess.planning.collision import TissueMap, sample_polyline
from raess.planning.ct_fixture import CTFixture
from raess.planning.grid import binarise
from raess.planning.transform import TransformError, apply, check_rigid
from raess.planning.volume import Volume

CHECK_STEP_MM = 0.25
CROP_EXTRA_MM = 3.0


class PathLoadError(ValueError):
    """The path cannot be executed; the message says why (the robot has not moved)."""


@dataclass(frozen=True)
class PlanFile:
    """The parts of a ``raess plan`` record (path.json) that execution needs."""

    source: Path
    ct_path: Path
    shape_xyz: tuple[int, int, int]
    spacing_mm: tuple[float, float, float]
    origin_mm: tuple[float, float, float]
    path_mm: np.ndarray  # (N, 3) CT mm
    path_voxel: np.ndarray  # (N, 3) voxel indices (x, y, z)
    threshold_hu: float
    scope_diameter_mm: float  # the scope the plan was made for
    embedded_T_robot_ct: np.ndarray | None  # ``raess plan --transform`` output, if any

    @property
    def length_mm(self) -> float:
        return float(np.linalg.norm(np.diff(self.path_mm, axis=0), axis=1).sum())


def _triple(rec: dict[str, Any], key: str, cast: type) -> tuple:
    v = rec[key]
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"ct.{key} must be three numbers, got {v!r}")
    return tuple(cast(x) for x in v)


def read_plan(file: str | Path) -> PlanFile:
    """Parse a ``raess plan`` JSON record; PathLoadError naming the file and the problem."""
    p = Path(file)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise PathLoadError(f"{p}: cannot read the path file ({exc.__class__.__name__}: {exc})") from None
    try:
        rec = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PathLoadError(f"{p}: not a JSON file ({exc}); expected the path.json of `raess plan`") from None
    try:
        if not isinstance(rec, dict) or "path" not in rec or "ct" not in rec:
            raise ValueError("no 'path' and 'ct' entries")
        ct = rec["ct"]
        mm = np.asarray(rec["path"]["mm"], float)
        vox = np.asarray(rec["path"]["voxel"], float)
        if mm.ndim != 2 or mm.shape[1] != 3 or len(mm) < 2:
            raise ValueError(f"path.mm must be N x 3 with N >= 2, got shape {mm.shape}")
        if vox.shape != mm.shape:
            raise ValueError(f"path.voxel shape {vox.shape} != path.mm shape {mm.shape}")
        if not (np.all(np.isfinite(mm)) and np.all(np.isfinite(vox))):
            raise ValueError("path has non-finite coordinates")
        ct_path = Path(ct["source"])
        if not ct_path.is_absolute():
            ct_path = (p.parent / ct_path).resolve()
        opts = rec.get("options", {})
        T = rec.get("robot", {}).get("T_robot_ct")
        return PlanFile(
            p, ct_path, _triple(ct, "shape_xyz", int), _triple(ct, "spacing_mm", float),
            _triple(ct, "origin_mm", float),
            mm, vox.astype(np.int64), float(opts.get("threshold_hu", -400.0)), float(opts["scope_diameter_mm"]),
            None if T is None else np.asarray(T, float),
        )  # fmt: skip
    except (KeyError, TypeError, ValueError) as exc:
        detail = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
        raise PathLoadError(f"{p}: not a `raess plan` path record ({detail})") from None


@dataclass
class PreparedPath:
    """A checked path, in robot coordinates, with the CT fixture that guards it."""

    plan: PlanFile
    path_robot_mm: np.ndarray  # (N, 3)
    T_robot_ct: np.ndarray
    registration_source: str
    ct_fixture: CTFixture
    min_clearance_mm: float  # re-computed on the CT, along the path sampled every CHECK_STEP_MM
    scope_radius_mm: float
    speed_mm_s: float

    def describe(self) -> str:
        return (
            f"path loaded: {len(self.path_robot_mm)} points, {self.plan.length_mm:.1f} mm, min clearance "
            f"{self.min_clearance_mm:.2f} mm >= scope radius {self.scope_radius_mm:.2f} mm, at <= "
            f"{self.speed_mm_s:g} mm/s, registration: {self.registration_source}; hold the left pedal to execute"
        )


def choose_registration(
    plan: PlanFile, procedure_T: np.ndarray | None, explicit_file: str | None
) -> tuple[np.ndarray, str]:
    """The CT -> robot transform: an explicit file, else the fiducial registration of this session, else the
    one embedded by ``raess plan --transform``; none of them is a refusal."""
    from raess.planning.transform import load_transform

    try:
        if explicit_file:
            return load_transform(explicit_file), f"file {explicit_file}"
        if procedure_T is not None:
            return check_rigid(procedure_T, "CT registration"), "fiducial registration of this session"
        if plan.embedded_T_robot_ct is not None:
            return check_rigid(plan.embedded_T_robot_ct, f"{plan.source}: robot.T_robot_ct"), "the plan's T_robot_ct"
    except TransformError as exc:
        raise PathLoadError(f"CT registration unusable: {exc}") from None
    raise PathLoadError(
        "no CT registration: register the CT to the robot first (fiducials), or give a CT->robot transform; "
        "the path is in CT coordinates and cannot be mapped"
    )


def _load_volume(plan: PlanFile) -> Volume:
    from raess.planning.loaders import CTLoadError, load_ct

    try:
        v = load_ct(plan.ct_path)
    except CTLoadError as exc:
        raise PathLoadError(f"{plan.source}: the plan's CT cannot be loaded: {exc}") from None
    if v.shape_xyz != plan.shape_xyz or not np.allclose(v.spacing, plan.spacing_mm, rtol=1e-5):
        raise PathLoadError(
            f"{plan.source}: the CT {plan.ct_path} is {v.shape_xyz} voxels at {v.spacing} mm, the plan was made on "
            f"{plan.shape_xyz} at {plan.spacing_mm}: not the same CT"
        )
    return v


def check_inside(plan: PlanFile, volume: Volume) -> None:
    vox = np.rint((plan.path_mm - np.asarray(volume.origin)) / np.asarray(volume.spacing)).astype(np.int64)
    out = np.nonzero(np.any((vox < 0) | (vox >= np.asarray(volume.shape_xyz)), axis=1))[0]
    if len(out):
        i = int(out[0])
        raise PathLoadError(
            f"{plan.source}: path point {i} at {plan.path_mm[i].round(2).tolist()} mm (voxel {vox[i].tolist()}) is "
            f"outside the CT {volume.shape_xyz}; {len(out)} point(s) outside"
        )


def crop_around(volume: Volume, points_mm: np.ndarray, margin_mm: float) -> Volume:
    lo = np.floor((points_mm.min(axis=0) - margin_mm - np.asarray(volume.origin)) / np.asarray(volume.spacing))
    hi = np.ceil((points_mm.max(axis=0) + margin_mm - np.asarray(volume.origin)) / np.asarray(volume.spacing))
    lo = np.clip(lo, 0, np.asarray(volume.shape_xyz) - 1).astype(int)
    hi = np.clip(hi + 1, 1, np.asarray(volume.shape_xyz)).astype(int)
    hu = volume.hu[lo[2] : hi[2], lo[1] : hi[1], lo[0] : hi[0]]
    origin = tuple(float(v) for v in volume.voxel_to_mm(lo))
    return Volume(np.ascontiguousarray(hu), volume.spacing, origin, volume.source)  # type: ignore[arg-type]


def airway_of(crop: Volume, start_mm: np.ndarray, threshold_hu: float) -> np.ndarray:
    """Air connected to the path's start inside the crop (26-neighbourhood, as the planner's grid)."""
    free = binarise(crop, threshold_hu)
    s = tuple(int(v) for v in crop.mm_to_voxel(start_mm)[::-1])
    if not free[s]:
        return np.zeros_like(free)
    lab, _ = ndimage.label(free, structure=np.ones((3, 3, 3), bool))
    return lab == lab[s]


def prepare_path(
    file: str | Path,
    cfg: Any,
    *,
    procedure_T: np.ndarray | None = None,
    registration_file: str | None = None,
) -> PreparedPath:
    """Everything up to driving: read, register, check inside / clearance, map, build the CT fixture."""
    plan = read_plan(file)
    T, source = choose_registration(plan, procedure_T, registration_file)
    volume = _load_volume(plan)
    check_inside(plan, volume)
    radius = float(cfg["endoscope"]["diameter_mm"]) / 2.0
    buffer = float(cfg["planning"]["ct_fixture_buffer_mm"])
    crop = crop_around(volume, plan.path_mm, radius + buffer + CROP_EXTRA_MM)
    airway = airway_of(crop, plan.path_mm[0], plan.threshold_hu)
    tissue = TissueMap(crop, ~airway)
    dense, seg = sample_polyline(plan.path_mm, CHECK_STEP_MM)
    d = tissue.distance(dense, radius + buffer + CROP_EXTRA_MM)
    i = int(np.argmin(d))
    min_c = float(d[i])
    if min_c < radius:
        raise PathLoadError(
            f"{plan.source}: the path passes {min_c:.2f} mm from tissue at {dense[i].round(2).tolist()} CT mm "
            f"(segment {int(seg[i])}), closer than this robot's scope radius {radius:.2f} mm (endoscope.diameter_mm "
            f"{2 * radius:g}; the plan was made for a {plan.scope_diameter_mm:g} mm scope); re-plan for this scope"
        )
    clearance = clearance_field(airway, crop.spacing_zyx)
    fixture = CTFixture(crop, clearance, T, 2 * radius, buffer, float(cfg["fixture"]["v0_mm_s"]))
    speed = float(cfg["planning"]["execution_speed_mm_s"])
    return PreparedPath(plan, apply(T, plan.path_mm), T, source, fixture, min_c, radius, speed)


def approach_clearance(fixture: CTFixture, a_robot: np.ndarray, b_robot: np.ndarray, step_mm: float = 0.5) -> float:
    """Smallest CT clearance (mm) on the straight approach a -> b (inf where it runs outside the CT crop)."""
    n = max(2, int(np.ceil(np.linalg.norm(b_robot - a_robot) / step_mm)) + 1)
    pts = a_robot + np.linspace(0.0, 1.0, n)[:, None] * (b_robot - a_robot)
    vals = [fixture.clearance_at(p) for p in pts]
    inside = [v for v in vals if v is not None]
    return float(min(inside)) if inside else float("inf")
