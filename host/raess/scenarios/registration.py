"""The ``registration`` scenario (paper 1 Fig. 11): tracker-to-robot registration over several tracker
placements, its error measured against the world's truth, as a box plot.

For each placement the world starts with another camera pose; the host clears the power-on stop and runs
the hand-eye registration as it would in a lab. The true error is evaluated at points spread over the
working volume around the nostril (a 40 mm cube), where the endoscope works: |T_reg p - T_true p|.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from raess.config import load_config
from raess.control.runtime import Devices, HostRuntime
from raess.gc_pauses import freeze_for_realtime
from raess.procedures.registration import register_tracker
from raess.procedures.service import Service
from raess.realtime import host_placement, on_loop_cpu, scheduling_restored
from raess.runner import WorldHandle
from raess.session import Session

PAPER_NOTE = "paper 1 Fig. 11: registration error over 10 tracker placements (box plot)"


def _test_points(nostril: np.ndarray, half: float = 20.0) -> np.ndarray:
    g = np.linspace(-half, half, 5)
    return np.array([nostril + np.array([x, y, z]) for x in g for y in g for z in g])


def run_registration(report_dir: Path | None, quick: bool, session_root: str) -> Path:
    from raess.scenarios.runner import make_roms

    cfg = load_config()
    session = Session.create(session_root)
    session.event("scenario", name="registration", quick=quick)
    placements = 2 if quick else 10
    for k in range(placements):
        print(f"[registration] tracker placement {k + 1}/{placements}", flush=True)
        world = WorldHandle(session.dir / f"world-{k}", extra=["--camera-seed", str(k), "--host", f"127.0.0.{50 + k}"])
        from raess_sim.world.control import ControlClient

        runtime = None
        ctl = ControlClient(world.endpoints["control"])
        try:
            devices = Devices.open(
                cfg, world.endpoints, session, make_roms(session.dir / "roms", cfg["tracker"]["tools"])
            )
            freeze_for_realtime()  # as a host's procedures run (raess.scenarios.runner.prepare_host)
            with scheduling_restored(), on_loop_cpu():
                host_placement()
                runtime = HostRuntime(cfg, devices, session)
                runtime.start()
                svc = Service(runtime)
                svc.clear_power_on_stop()
                ctl.call("pedal", which="left", pressed=True)  # the dead-man, held while the robot moves
                reg = register_tracker(svc, n_poses=8 if quick else 12)
            truth = json.loads((session.dir / f"world-{k}" / "scene_truth.json").read_text())
            true_rt = np.linalg.inv(np.array(truth["cam_from_world"]))
            pts_world = _test_points(np.array(truth["nostril_mm"]))
            pts_cam = (np.linalg.inv(true_rt) @ np.c_[pts_world, np.ones(len(pts_world))].T).T
            est = (reg.robot_from_tracker @ pts_cam.T).T[:, :3]
            err = np.linalg.norm(est - pts_world, axis=1)
            session.event("placement", index=k, fre_mm=reg.fre_mm, tre_estimate_mm=reg.tre_mm,
                          true_error_mm=err.round(4).tolist())  # fmt: skip
        finally:
            if runtime is not None:
                runtime.close()
            ctl.close()
            world.stop()
    session.close()
    out = report_dir or session.dir / "report"
    make_registration_report(session.dir, out)
    return out


def make_registration_report(session: Path, out: Path) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    rows = [json.loads(x) for x in (session / "events.jsonl").read_text().splitlines() if '"placement"' in x]
    if not rows:
        raise RuntimeError(f"{session}: no registration placements recorded")
    errs = [np.array(r["true_error_mm"]) for r in rows]
    summary = {
        "scenario": "registration",
        "session": str(session),
        "placements": [
            {
                "index": r["index"],
                "fre_mm": r["fre_mm"],
                "tre_estimate_mm": r["tre_estimate_mm"],
                "true_error_mean_mm": float(e.mean()),
                "true_error_max_mm": float(e.max()),
            }
            for r, e in zip(rows, errs, strict=True)
        ],
        "true_error_mean_mm": float(np.mean([e.mean() for e in errs])),
        "paper": PAPER_NOTE,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.boxplot(errs, tick_labels=[str(r["index"] + 1) for r in rows])
    ax.plot(range(1, len(rows) + 1), [r["fre_mm"] for r in rows], "x", label="FRE")
    ax.set_xlabel("tracker placement")
    ax.set_ylabel("registration error in the working volume (mm)")
    ax.legend()
    ax.set_title("Registration error against the world's truth (paper 1 Fig. 11)")
    fig.tight_layout()
    fig.savefig(out / "registration_error.png", dpi=110)
    plt.close(fig)
    lines = ["# Report: registration", "", "| placement | FRE mm | TRE estimate mm | true mean mm | true max mm |",
             "|---|---|---|---|---|"]  # fmt: skip
    for p in summary["placements"]:
        lines.append(f"| {p['index'] + 1} | {p['fre_mm']:.3f} | {p['tre_estimate_mm']:.3f} | "
                     f"{p['true_error_mean_mm']:.3f} | {p['true_error_max_mm']:.3f} |")  # fmt: skip
    lines += ["", "![registration error](registration_error.png)", ""]
    (out / "README.md").write_text("\n".join(lines))
    return summary
