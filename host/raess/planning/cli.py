"""``raess plan``: plan an endoscope path on a CT (paper 2), write it as JSON/CSV and optionally render the
virtual endoscopy. Hooked into the main CLI as ``add_arguments(parser)`` + ``run(args) -> int``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from raess.planning.defaults import PlanningDefaults


def _triple(text: str) -> tuple[float, float, float]:
    parts = text.replace(" ", "").split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z, got {text!r}")
    try:
        x, y, z = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, got {text!r}") from None
    return x, y, z


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = PlanningDefaults.load()
    parser.add_argument("ct", type=Path, help="CT: a DICOM folder, a NIfTI file or an InVesalius .inv3 project")
    parser.add_argument("--start", type=_triple, required=True, help="start point X,Y,Z (e.g. in front of the nostril)")
    parser.add_argument("--target", type=_triple, required=True, help="target point X,Y,Z (e.g. a sinus opening)")
    parser.add_argument("--units", choices=("mm", "voxel"), default="mm", help="units of --start/--target")
    parser.add_argument("--scope-diameter-mm", type=float, default=d.scope_diameter_mm, help="endoscope tip diameter D")
    parser.add_argument("--threshold-hu", type=float, default=d.threshold_hu, help="air/tissue threshold (eq. 1)")
    parser.add_argument("--clearance-weight", type=float, default=d.clearance_cost_weight, help="clearance cost w")
    parser.add_argument("--transform", type=Path, help="CT->robot 4x4 transform (.json or .npy)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--render", action="store_true", help="render the virtual endoscopy fly-through")
    parser.add_argument("--frames", type=int, default=48, help="fly-through frames with --render")
    parser.add_argument("--view-angle-deg", type=float, default=d.view_angle_deg, help="endoscope field of view")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from raess.planning.loaders import CTLoadError, load_ct
    from raess.planning.output import write_plan
    from raess.planning.planner import PlanningError, PlanOptions, plan
    from raess.planning.progress import Progress
    from raess.planning.transform import TransformError, load_transform

    prog = "raess plan"
    steps = ["load CT", "grid (eq. 1) and airway", "clearance field", "A* search", "smoothing and collision check"]
    if args.render:
        steps.append("virtual endoscopy")
    try:
        T = load_transform(args.transform) if args.transform else None
        options = PlanOptions(args.scope_diameter_mm, args.threshold_hu, args.clearance_weight)
    except (TransformError, ValueError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    with Progress(steps, enabled=not args.no_progress) as bar:
        try:
            bar.step("load CT")
            volume = load_ct(args.ct)
        except CTLoadError as exc:
            print(f"{prog}: {exc}", file=sys.stderr)
            return 2
        start, target = (_to_voxel(volume, p, args.units) for p in (args.start, args.target))
        try:
            result = plan(volume, start, target, options, progress=bar.step)
        except PlanningError as exc:
            bar.close()
            print(f"{prog}: no path ({exc.reason}): {exc}", file=sys.stderr)
            return 1
        files = write_plan(result, args.out, T)
        if args.render:
            bar.step("virtual endoscopy")
            from raess.planning.endoscopy import render_flythrough

            files.update(
                render_flythrough(
                    result, args.out / "endoscopy", n_frames=args.frames, view_angle_deg=args.view_angle_deg
                )
            )
    print(
        f"path: {result.length_mm:.1f} mm ({len(result.path_mm)} points, A* {result.search.length_mm:.1f} mm, "
        f"{result.search.expanded} nodes in {result.search.seconds * 1000:.0f} ms), "
        f"min clearance {result.min_clearance_mm:.2f} mm for a {options.scope_diameter_mm:g} mm scope"
    )
    for kind, f in files.items():
        print(f"  {kind}: {f}")
    return 0


def _to_voxel(volume, p: tuple[float, float, float], units: str) -> tuple[int, int, int]:
    if units == "voxel":
        return tuple(round(v) for v in p)  # type: ignore[return-value]
    return tuple(int(v) for v in volume.mm_to_voxel(np.asarray(p)))  # type: ignore[return-value]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="raess plan", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
