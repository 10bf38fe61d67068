"""``raess report SESSION``: a scenario's report, computed from the session directory only.

Tracking error (paper 1 Table 4): the endoscope tip's deviation from where the strategy wants it,
evaluated on the world's ground truth (``world/world.csv``: instrument and scope tip at the same instants),
while the left pedal was held, after a settling time. The ideal tip is placed with the same geometry as
the host (Table 3 strategy, azimuth kept from the actual scope position), so the number measures how
well the robot holds D_IE and theta_IE around the moving instrument. Plots: error over time per axis,
and the paths of instrument and scope tip.
"""

from __future__ import annotations

import contextlib
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from raess.config import load_config
from raess.tracking.target import TargetError, hold_azimuth_reference, strategy_from_config, target_pose

PAPER_TABLE4_MEAN_MM = {"x": 1.6, "y": 2.1, "z": 0.8}
SETTLE_S = 2.0


class ReportError(RuntimeError):
    pass


def _events(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a crash may leave a torn last line; everything before it counts
    return out


def bringup_done_mono(session: Path) -> float:
    """When the host's bring-up ended (host monotonic clock; the world's events carry the same clock as
    ``mono``): the left pedal is held during bring-up's moves too, so the following windows start after it."""
    done = [e for e in _events(session / "events.jsonl") if e.get("kind") == "bringup_done"]
    return float(done[-1]["mono"]) if done else float("-inf")


def _follow_windows(world_events: list[dict[str, Any]], after_mono: float = float("-inf")) -> list[tuple[float, float]]:
    """The left pedal's held windows (world clock) that began after ``after_mono`` (host monotonic)."""
    wins, start = [], None
    for e in world_events:
        if e.get("kind") == "pedal" and e.get("which") == "left" and e.get("mono", float("inf")) >= after_mono:
            if e["pressed"] and start is None:
                start = e["t"]
            elif not e["pressed"] and start is not None:
                wins.append((start, e["t"]))
                start = None
    if start is not None:
        wins.append((start, float("inf")))
    return wins


def instrument_axis(world: Path, nostril: dict[str, Any]) -> np.ndarray:
    """The instrument's shaft direction: the world's own (its shaft lies along the true nasal axis,
    ``scene_truth.json``), else -- a session without a simulated world -- the host's nostril fit. Not the
    fit when the truth is there: the fit's normal is itself an estimate (measured up to 5 deg off), and a
    tilt in the plane of the scope's offset moves the ideal tip by D_IE x tilt (0.87 mm at 10 mm, 5 deg),
    which would be charged to the tracking."""
    truth = world / "scene_truth.json"
    if not truth.exists():
        return np.asarray(nostril["normal"], float)
    try:
        axis = np.asarray(json.loads(truth.read_text())["nasal_axis"], float).reshape(3)
    except (OSError, KeyError, TypeError, ValueError) as exc:  # never a silent fall-back to the estimate
        raise ReportError(f"{truth}: no usable nasal_axis ({type(exc).__name__}: {exc})") from None
    return axis


def tracking_errors(session: Path) -> tuple[np.ndarray, np.ndarray]:
    """(times, per-axis error vectors in mm) of the scope tip against its ideal position."""
    cfg = load_config()
    strategy = strategy_from_config(cfg["tracking"])
    world = session / "world"
    wins = _follow_windows(_events(world / "world_events.jsonl"), bringup_done_mono(session))
    nostril = next((e for e in _events(session / "events.jsonl") if e.get("kind") == "nostril"), None)
    if not wins or nostril is None:
        raise ReportError(f"{session}: no following window or no nostril fit recorded")
    axis = instrument_axis(world, nostril)
    ts, errs = [], []
    with open(world / "world.csv") as f:
        for row in csv.DictReader(f):
            t = float(row["t"])
            if not any(a + SETTLE_S <= t <= b for a, b in wins):
                continue
            inst = np.array([float(row["instr_x"]), float(row["instr_y"]), float(row["instr_z"])])
            tip = np.array([float(row["tip_x"]), float(row["tip_y"]), float(row["tip_z"])])
            try:
                ref = hold_azimuth_reference(inst, axis, tip)
                ideal = target_pose(strategy, inst, axis, ref).tip_mm
            except TargetError:
                continue
            ts.append(t)
            errs.append(tip - ideal)
    if not errs:
        raise ReportError(f"{session}: no ground-truth samples inside the following window")
    return np.array(ts), np.array(errs)


def table4(errs: np.ndarray) -> dict[str, dict[str, float]]:
    out = {}
    for i, ax in enumerate("xyz"):
        e = np.abs(errs[:, i])
        out[ax] = {"max": float(e.max()), "min": float(e.min()), "mean": float(e.mean()),
                   "mse": float(np.mean(errs[:, i] ** 2))}  # fmt: skip
    return out


def run_validity(session: Path) -> dict[str, Any]:
    """Did the run measure what it claims? A stop during the run (a HOST_LOST on a starved machine, a force
    stop) or no servo command at all makes its numbers meaningless: the report says so instead of
    presenting them as results (the host's own command record, ``commands.jsonl``)."""
    path = session / "commands.jsonl"
    stops: list[str] = []
    servo = 0
    after = bringup_done_mono(session)  # bring-up's own power-on stop is not part of the run
    if path.exists():
        for line in path.read_text().splitlines():
            if '"servoL"' in line:
                servo += 1
            elif '"STOPPED"' in line:
                with contextlib.suppress(json.JSONDecodeError):
                    rec = json.loads(line)
                    if float(rec.get("t", float("inf"))) >= after:
                        stops.append(str(rec.get("reason", "")))
    problems = [f"stopped during the run: {r}" for r in stops] + ([] if servo else ["no servoL command was sent"])
    return {"valid": not problems, "problems": problems, "servo_commands": servo}


def make_report(session: Path, out: Path) -> dict[str, Any]:
    """The scenario's own report, with :func:`run_validity` added to its ``summary.json``."""
    summary = _make_report(session, out)
    if isinstance(summary, dict) and "validity" not in summary:
        summary["validity"] = run_validity(session)
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        if not summary["validity"]["valid"]:
            readme = out / "README.md"
            note = "**Not a valid run**: " + "; ".join(summary["validity"]["problems"]) + "\n\n"
            readme.write_text(note + (readme.read_text() if readme.exists() else ""))
    return summary


def _make_report(session: Path, out: Path) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    events = _events(session / "events.jsonl")
    scenario = next((e for e in events if e.get("kind") == "scenario"), {})
    if scenario.get("name") == "fixture-position":
        from raess.scenarios.fixture_position import make_fixture_position_report

        return make_fixture_position_report(session, out)
    if scenario.get("name") == "planned-path":  # planned-path execution
        from raess.scenarios.planned_path import make_planned_path_report

        return make_planned_path_report(session, out)
    if scenario.get("name") == "fixture-orientation":
        from raess.scenarios.fixture_orientation import make_fixture_orientation_report

        return make_fixture_orientation_report(session, out)
    if scenario.get("name") == "registration":
        from raess.scenarios.registration import make_registration_report

        return make_registration_report(session, out)
    summary: dict[str, Any] = {
        "session": str(session),
        "scenario": scenario.get("name"),
        "quick": scenario.get("quick"),
    }
    reg = next((e for e in events if e.get("kind") == "registration"), None)
    if reg:
        summary["registration"] = {"fre_mm": reg["fre_mm"], "tre_mm": reg["tre_mm"]}
    stats = next((e for e in events if e.get("kind") == "loop_stats"), None)
    if stats:
        summary["loop"] = {"cycles": stats["cycles"], "deadline_misses": stats["deadline_misses"]}
    ts, errs = tracking_errors(session)
    summary["tracking_error_mm"] = table4(errs)
    summary["paper_table4_mean_mm"] = PAPER_TABLE4_MEAN_MM
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, ax in enumerate("xyz"):
        axes[i].plot(ts - ts[0], errs[:, i], lw=0.8)
        axes[i].axhline(PAPER_TABLE4_MEAN_MM[ax], ls="--", c="grey", lw=0.8, label="paper mean |e|")
        axes[i].axhline(-PAPER_TABLE4_MEAN_MM[ax], ls="--", c="grey", lw=0.8)
        axes[i].set_ylabel(f"e_{ax} (mm)")
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("time while following (s)")
    fig.suptitle(f"Tracking error per axis ({summary['scenario']})")
    fig.tight_layout()
    fig.savefig(out / "tracking_error.png", dpi=110)
    plt.close(fig)
    lines = [f"# Report: {summary['scenario']} ({session.name})", "", "| axis | max | min | mean | MSE | paper mean |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for ax, s in summary["tracking_error_mm"].items():
        lines.append(f"| {ax} | {s['max']:.3f} | {s['min']:.3f} | {s['mean']:.3f} | {s['mse']:.4f} | "
                     f"{PAPER_TABLE4_MEAN_MM[ax]} |")  # fmt: skip
    if reg:
        lines += ["", f"Registration: FRE {reg['fre_mm']:.3f} mm, TRE estimate {reg['tre_mm']:.3f} mm."]
    lines += ["", "![tracking error](tracking_error.png)", ""]
    (out / "README.md").write_text("\n".join(lines))
    return summary
