"""Scenario ``planned-path`` (paper 2's C->D stage on the whole simulated OR): plan, register, execute, report.

1. ``raess plan`` (the real command line) on the synthetic nasal CT (:mod:`raess.planning.synthetic_ct`)
   for the configured scope, with a clearance cost (a shortest path hugs the mucosa at exactly the scope
   radius, where the CT fixture allows no speed);
2. the world with ``--phantom-ct`` on the same CT (its tissue is that CT; it publishes ``world_from_ct``);
3. the host prepares as in every scenario (power-on stop, hand-eye registration, nostril fit, fixtures),
   then registers the CT by paired fiducials touched with the tracked pointer
   (:mod:`raess.procedures.ct_registration`), checked against the world's ``world_from_ct``;
4. over the operator socket: a ``load_path`` that must be refused (no such file), then the plan's path.json;
5. the simulated surgeon holds the left pedal; at 40 % of the path releases it for 1.5 s (the robot must
   hold), presses again until the path is complete.

The report (:func:`make_planned_path_report`) is computed from the session directory alone: the executed
path is the robot's own record (``world/robot/ur5_truth.csv``, the TCP = the scope tip) against the plan
placed where the world really put the CT; clearance on the executed path from the CT itself.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from raess.config import load_config
from raess.planning.transform import apply

CLEARANCE_WEIGHT = 5.0
REST_CT_MM = np.array([35.0, 0.0, 25.0])  # where the pointer rests while the path runs (beside the face)
RELEASE_AT = 0.4  # fraction of the plan after which the dead-man is released once
RELEASE_S = 1.5
STOP_ALLOWANCE_S = 0.3  # after a release the robot is judged at rest from here on


def _events(path: Path) -> list[dict[str, Any]]:
    out = []
    if path.exists():
        for line in path.read_text().splitlines():
            with contextlib.suppress(json.JSONDecodeError):
                out.append(json.loads(line))
    return out


def run_plan(ct: Path, out: Path, scope_diameter_mm: float) -> dict[str, Any]:
    from raess.planning.synthetic_ct import START_VOXEL, TARGET_VOXEL

    cmd = [sys.executable, "-m", "raess", "plan", str(ct), "--start", ",".join(map(str, START_VOXEL)),
           "--target", ",".join(map(str, TARGET_VOXEL)), "--units", "voxel", "--scope-diameter-mm",
           f"{scope_diameter_mm:g}", "--clearance-weight", f"{CLEARANCE_WEIGHT:g}", "--out", str(out),
           "--no-progress"]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise RuntimeError(f"raess plan failed ({r.returncode}): {r.stderr.strip() or r.stdout.strip()}")
    return {"command": cmd, "stdout": r.stdout.strip()}


class _AsyncCall:
    """One operator-socket command from a thread (the reply comes while the control loop runs)."""

    def __init__(self, sock: str, cmd: str, **kw: Any) -> None:
        from raess.control.operator_socket import OperatorClient

        self.reply: dict[str, Any] | None = None

        def run() -> None:
            client = OperatorClient(sock, timeout=60.0)
            try:
                self.reply = client.call(cmd, **kw)
            finally:
                client.close()

        self.thread = threading.Thread(target=run, name=f"op-{cmd}", daemon=True)
        self.thread.start()


def _call_while_running(runtime: Any, cmd: str, timeout: float, **kw: Any) -> dict[str, Any]:
    call = _AsyncCall(runtime.operator.path, cmd, **kw)
    runtime.run(timeout, should_stop=lambda: call.reply is not None)
    if call.reply is None:
        raise RuntimeError(f"no reply to {cmd} within {timeout} s")
    return call.reply


def run_planned_path(
    report_dir: Path | None, quick: bool, session_root: str = "sessions", robot_host: str | None = None
) -> Path:
    from raess_sim.world.control import ControlClient

    from raess.planning.synthetic_ct import FIDUCIALS_CT_MM, START_VOXEL, write_nasal_ct
    from raess.procedures.ct_registration import register_ct, registration_error
    from raess.procedures.service import Service
    from raess.realtime import normal_scheduling
    from raess.runner import WorldHandle
    from raess.scenarios.runner import close_runtime, prepare_host, refuse_if_stopped
    from raess.session import Session

    def log(m: str) -> None:
        print(f"[planned-path] {m}", flush=True)

    cfg = load_config()
    session = Session.create(session_root)
    session.event("scenario", name="planned-path", quick=quick)
    ct = write_nasal_ct(session.dir / "ct" / "nasal.nii.gz")
    log(f"planning on {ct}")
    planned = run_plan(ct, session.dir / "plan", float(cfg["endoscope"]["diameter_mm"]))
    session.event("plan", **planned)
    log(planned["stdout"].splitlines()[0])
    extra = ["--phantom-ct", str(ct), "--phantom-ct-start", ",".join(map(str, START_VOXEL))]
    world = WorldHandle(session.dir / "world", extra=extra + (["--host", robot_host] if robot_host else []))
    ctl = ControlClient(world.endpoints["control"])
    T_true = np.asarray(world.endpoints["phantom"]["world_from_ct"], float)  # the check, never used to drive
    runtime = None
    try:
        runtime = prepare_host(cfg, world.endpoints, session, ctl, quick, log=log)
        log("registering the CT: the surgeon touches the fiducials with the tracked pointer")
        svc = Service(runtime)
        robot_from_tracker = runtime.loop.registration
        reg = register_ct(svc, robot_from_tracker, FIDUCIALS_CT_MM,
                          lambda i, p: ctl.call("point", mm=apply(T_true, p)[0].tolist()))  # fmt: skip
        ctl.call("point", mm=apply(T_true, REST_CT_MM)[0].tolist())
        reg.save(session.dir / "ct_registration.json")
        plan_mm = np.asarray(json.loads((session.dir / "plan" / "path.json").read_text())["path"]["mm"])
        err = registration_error(reg.T_robot_ct, T_true, plan_mm)
        session.event("ct_registration", fre_mm=reg.fre_mm, residuals_mm=reg.residuals_mm,
                      tre_expected_max_mm=float(reg.tre_mm(plan_mm).max()), error_vs_world=err,
                      fiducials=len(reg.fiducials_ct_mm))  # fmt: skip
        log(f"CT registration FRE {reg.fre_mm:.3f} mm; error on the path vs the world: max {err['max_mm']:.3f} mm")
        runtime.call(lambda: setattr(runtime.paths, "ct_registration", reg.T_robot_ct))
        bad = _call_while_running(runtime, "load_path", 20.0, file=str(session.dir / "no-such-path.json"))
        session.event("load_path_reply", case="missing file", **bad)
        if bad.get("ok"):
            raise RuntimeError(f"a missing path file was accepted: {bad}")
        good = _call_while_running(runtime, "load_path", 60.0, file=str(session.dir / "plan" / "path.json"))
        session.event("load_path_reply", case="plan", **good)
        log(f"load_path: {good['reply']}")
        if not good.get("ok"):
            raise RuntimeError(f"the plan was refused: {good['reply']}")
        refuse_if_stopped(runtime, session, log)
        f = runtime.paths.follower
        budget = 2.0 * f.length_mm / f.speed_mm_s + 15.0
        release_s = f.approach_mm + RELEASE_AT * (f.length_mm - f.approach_mm)
        ctl.call("pedal", which="left", pressed=True)
        t0 = time.monotonic()
        runtime.run(budget, should_stop=lambda: f.s_mm >= release_s)
        ctl.call("pedal", which="left", pressed=False)
        session.event("dead_man_release", progress_mm=f.s_mm)
        runtime.run(RELEASE_S)
        ctl.call("pedal", which="left", pressed=True)
        runtime.run(max(1.0, budget - (time.monotonic() - t0)), should_stop=lambda: f.done)
        ctl.call("pedal", which="left", pressed=False)
        runtime.run(0.5)
        log(f"executed: done={f.done} in {time.monotonic() - t0:.1f} s")
        st = runtime.loop.stats
        session.event("loop_stats", cycles=st.cycles, deadline_misses=st.deadline_misses)
        session.event("path_result", **f.status())
    finally:
        if runtime is not None:
            close_runtime(runtime)
        ctl.close()
        world.stop()
        session.close()
    normal_scheduling()  # the report is batch work (raess.realtime); run_scenario restores the caller's policy
    out = report_dir or session.dir / "report"
    make_planned_path_report(session.dir, out)
    return out


# ---- the report --------------------------------------------------------------------------------------
def _read_truth(robot_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    ts, ps = [], []
    with open(robot_dir / "ur5_truth.csv") as fh:
        for row in csv.DictReader(fh):
            ts.append(float(row["t"]))
            ps.append((float(row["x"]), float(row["y"]), float(row["z"])))
    return np.array(ts), np.array(ps) * 1000.0


def _world_clock(world: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, rt, f = [], [], []
    with open(world / "world.csv") as fh:
        for row in csv.DictReader(fh):
            t.append(float(row["t"]))
            rt.append(float(row["robot_t"]))
            f.append(float(row["f_mag"]))
    t_a, rt_a = np.array(t), np.array(rt)
    ok = np.isfinite(rt_a)
    return t_a[ok], rt_a[ok], np.array(f)[ok]


def polyline_distance(points: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to a polyline and the arc length of its closest point."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    L2 = np.einsum("ij,ij->i", d, d)
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(L2))])
    dist, arc = np.empty(len(points)), np.empty(len(points))
    for i, p in enumerate(points):
        t = np.clip(np.einsum("ij,ij->i", p - a, d) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        e = np.linalg.norm(a + t[:, None] * d - p, axis=1)
        k = int(np.argmin(e))
        dist[i], arc[i] = e[k], cum[k] + t[k] * np.sqrt(L2[k])
    return dist, arc


def executed_path(session: Path) -> dict[str, Any]:
    """The executed path from the world's record, with its deviation from the plan and its clearance."""
    from raess.planning.collision import TissueMap
    from raess.planning.grid import build_grid
    from raess.planning.loaders import load_ct
    from raess.scenarios.report import ReportError, _follow_windows, bringup_done_mono

    world = session / "world"
    ep = json.loads((world / "endpoints.json").read_text())
    T_true = np.asarray(ep["phantom"]["world_from_ct"], float)
    plan = json.loads((session / "plan" / "path.json").read_text())
    plan_ct = np.asarray(plan["path"]["mm"], float)
    plan_w = apply(T_true, plan_ct)
    events = _events(session / "events.jsonl")
    loaded = next((e for e in events if e.get("kind") == "path_loaded"), None)
    wins = _follow_windows(_events(world / "world_events.jsonl"), bringup_done_mono(session))
    if loaded is None or not wins:
        raise ReportError(f"{session}: no path was loaded or the left pedal was never held")
    wt, wrt, fmag = _world_clock(world)
    t_r, p_r = _read_truth(world / "robot")
    to_robot = lambda t: float(np.interp(t, wt, wrt))  # noqa: E731
    t0, t1 = to_robot(wins[0][0]), to_robot(min(wins[-1][1], wt[-1]))
    sel = (t_r >= t0) & (t_r <= t1)
    t, p = t_r[sel], p_r[sel]
    dist, arc = polyline_distance(p, plan_w)
    length = float(np.linalg.norm(np.diff(plan_w, axis=0), axis=1).sum())
    started = np.nonzero(arc > 0.5)[0]
    if not len(started):
        raise ReportError(f"{session}: the robot never got onto the planned path")
    on = np.arange(started[0], len(p))
    intended = apply(np.asarray(loaded["T_robot_ct"], float), plan_ct)  # where the host meant it to be
    dist_host, _ = polyline_distance(p[on], intended)
    volume = load_ct(Path(plan["ct"]["source"]))
    radius = float(load_config()["endoscope"]["diameter_mm"]) / 2.0
    grid = build_grid(volume, tuple(plan["start"]["voxel"][::-1]), plan["options"]["threshold_hu"])
    p_ct = apply(np.linalg.inv(T_true), p[on])
    clear = TissueMap(volume, ~grid.airway).distance(p_ct, radius + 6.0)
    reached = np.nonzero(arc[on] >= length - 0.5)[0]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.maximum(np.diff(t), 1e-6)
    k = max(1, int(np.searchsorted(t - t[0], 0.2)))  # the tip's speed over 0.2 s windows (servo transients aside)
    speed_s = np.linalg.norm(p[k:] - p[:-k], axis=1) / (t[k:] - t[:-k]) if len(p) > k else speed
    in_exec = (wt >= wins[0][0]) & (wt <= wins[-1][1])
    still = []
    for (_a, b), (c, _d) in itertools.pairwise(wins):
        m = (t_r >= to_robot(b + STOP_ALLOWANCE_S)) & (t_r <= to_robot(c))
        if m.any():
            # the record carries the robot's 0.1 mm repeatability noise on every sample: the motion is judged
            # on a 0.2 s moving average (noise / 5), not on the distance between two noisy samples
            q = p_r[m]
            w = max(1, min(len(q), round(0.2 / max(float(np.median(np.diff(t_r))), 1e-4))))
            kernel = np.ones(w) / w
            qs = np.column_stack([np.convolve(q[:, i], kernel, mode="valid") for i in range(3)])
            still.append(float(np.linalg.norm(qs - qs[0], axis=1).max()))
    return {
        "t": t, "p": p, "plan_w": plan_w, "plan_ct": plan_ct, "on": on, "dist": dist, "arc": arc,
        "dist_host": dist_host, "clearance": clear, "radius": radius, "length": length, "windows": wins,
        "t_reach": float(t[on][reached[0]]) if len(reached) else None, "t_start": float(t[on][0]),
        "final_to_target": float(np.linalg.norm(p[-1] - plan_w[-1])), "speed_max": float(speed_s.max()),
        "speed_peak": float(speed.max()),
        "force_max": float(fmag[in_exec].max()) if in_exec.any() else 0.0, "still": still,
        "planned_min_clearance": float(plan["min_clearance_mm"]), "loaded": loaded,
        "held_s": float(sum(min(b, wt[-1]) - a for a, b in wins)),
    }  # fmt: skip


def make_planned_path_report(session: Path, out: Path) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    events = _events(session / "events.jsonl")
    scen = next((e for e in events if e.get("kind") == "scenario"), {})
    x = executed_path(session)
    cfg = load_config()
    on, dist = x["on"], x["dist"]
    creg = next((e for e in events if e.get("kind") == "ct_registration"), {})
    treg = next((e for e in events if e.get("kind") == "registration"), {})
    replies = [e for e in events if e.get("kind") == "load_path_reply"]
    stats = next((e for e in events if e.get("kind") == "loop_stats"), {})
    held = x["held_s"]
    c_fin = x["clearance"][np.isfinite(x["clearance"])]
    summary: dict[str, Any] = {
        "session": str(session),
        "scenario": "planned-path",
        "quick": scen.get("quick"),
        "plan": {"length_mm": x["length"], "points": len(x["plan_ct"]), "min_clearance_mm": x["planned_min_clearance"],
                 "scope_radius_mm": x["radius"]},
        "registration": {
            "tracker_hand_eye_fre_mm": treg.get("fre_mm"),
            "ct_fiducials": creg.get("fiducials"),
            "ct_fre_mm": creg.get("fre_mm"),
            "ct_expected_tre_max_mm": creg.get("tre_expected_max_mm"),
            "ct_error_vs_world_on_path_mm": creg.get("error_vs_world"),
        },
        "deviation_mm": {"max": float(dist[on].max()), "mean": float(dist[on].mean()),
                         "rms": float(np.sqrt(np.mean(dist[on] ** 2))), "p95": float(np.percentile(dist[on], 95))},
        "tracking_deviation_mm": {"max": float(x["dist_host"].max()), "mean": float(x["dist_host"].mean())},
        "clearance": {"min_executed_mm": float(c_fin.min()) if len(c_fin) else None,
                      "scope_radius_mm": x["radius"],
                      "met": bool(len(c_fin) == 0 or c_fin.min() >= x["radius"])},
        "reached_target": x["t_reach"] is not None,
        "final_distance_to_target_mm": x["final_to_target"],
        "duration_s": {"pedal_held": held, "plan_part": None if x["t_reach"] is None else x["t_reach"] - x["t_start"]},
        "speed_mm_s": {"configured": float(cfg["planning"]["execution_speed_mm_s"]), "max_measured": x["speed_max"],
                       "window_s": 0.2, "peak_one_cycle": x["speed_peak"]},
        "dead_man": {"releases": len(x["windows"]) - 1, "moved_while_released_mm": x["still"],
                     "stop_allowance_s": STOP_ALLOWANCE_S},
        "max_contact_force_n": x["force_max"],
        "load_path_replies": [{"case": r.get("case"), "ok": r.get("ok"), "reply": r.get("reply")} for r in replies],
        "loop": {"cycles": stats.get("cycles"), "deadline_misses": stats.get("deadline_misses")},
    }  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    _plots(x, out, plt)
    r = summary
    lines = [
        f"# Report: planned-path ({session.name})", "",
        "Paper 2's C->D stage: the plan of `raess plan` executed on the simulated OR, measured on the robot's own "
        "record against the plan placed where the world put the CT.", "",
        "| quantity | value |", "|---|---|",
        f"| plan length / points | {r['plan']['length_mm']:.1f} mm / {r['plan']['points']} |",
        f"| CT registration FRE ({creg.get('fiducials')} fiducials) | {creg.get('fre_mm', float('nan')):.3f} mm |",
        f"| CT registration error on the path (vs world) | max {creg['error_vs_world']['max_mm']:.3f} mm, "
        f"{creg['error_vs_world']['rotation_deg']:.3f} deg |",
        f"| deviation from the plan (max / mean / p95) | {r['deviation_mm']['max']:.3f} / "
        f"{r['deviation_mm']['mean']:.3f} / {r['deviation_mm']['p95']:.3f} mm |",
        f"| deviation from the intended path (host's registration) | max {r['tracking_deviation_mm']['max']:.3f} mm |",
        f"| min clearance on the executed path | {r['clearance']['min_executed_mm']:.2f} mm (scope radius "
        f"{x['radius']:.2f} mm; met: {r['clearance']['met']}) |",
        f"| reached target | {r['reached_target']} ({r['final_distance_to_target_mm']:.2f} mm from D at the end) |",
        f"| pedal held / plan part | {held:.1f} s / {r['duration_s']['plan_part'] or float('nan'):.1f} s |",
        f"| speed max (configured) | {x['speed_max']:.2f} ({r['speed_mm_s']['configured']:g}) mm/s |",
        f"| moved while the dead-man was released | {', '.join(f'{v:.3f}' for v in x['still'])} mm |",
        f"| max contact force | {x['force_max']:.3f} N |", "",
        "![projections](path_projections.png)", "", "![deviation](deviation_along_path.png)", "",
    ]  # fmt: skip
    (out / "README.md").write_text("\n".join(lines))
    return summary


def _plots(x: dict[str, Any], out: Path, plt: Any) -> None:
    p, plan, on = x["p"], x["plan_w"], x["on"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6))
    for ax, (i, j) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        ax.plot(plan[:, i], plan[:, j], "-", c="tab:blue", lw=2.5, alpha=0.5, label="plan (world truth)")
        ax.plot(p[:, i], p[:, j], "-", c="tab:red", lw=0.9, label="executed (ur5_truth)")
        ax.plot(*plan[0, [i, j]], "go", label="C (start)")
        ax.plot(*plan[-1, [i, j]], "ks", label="D (target)")
        ax.set_xlabel(f"{'xyz'[i]} (mm)")
        ax.set_ylabel(f"{'xyz'[j]} (mm)")
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=7)
    fig.suptitle("Planned vs executed path, robot base frame (projections)")
    fig.tight_layout()
    fig.savefig(out / "path_projections.png", dpi=110)
    plt.close(fig)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    a1.plot(x["arc"][on], x["dist"][on], ".", ms=2)
    a1.set_ylabel("deviation from plan (mm)")
    c = x["clearance"]
    a2.plot(x["arc"][on], np.where(np.isfinite(c), c, np.nan), ".", ms=2, label="executed tip")
    a2.axhline(x["radius"], c="r", ls="--", label="scope radius")
    a2.set_ylabel("clearance to tissue (mm)")
    a2.set_xlabel("arc length along the plan (mm)")
    a2.legend(fontsize=8)
    fig.suptitle("Deviation and clearance along the path")
    fig.tight_layout()
    fig.savefig(out / "deviation_along_path.png", dpi=110)
    plt.close(fig)
