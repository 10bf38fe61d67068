"""The control loop's budgets (``docs/control-loop.md``; in ``make bench``), measured on the whole simulated OR.

The real world (``raess sim all``: UR5 over RTDE, NDI tracker over the Combined API, native firmware), the
real tracker client and ur-rtde, and the host prepared as for a scenario (power-on stop cleared, hand-eye
registration, nostril fit, fixtures), then following the ``tracking`` scenario's hand (paper 1 Fig. 10):

* loop compute per cycle (p50 / p99) and deadline misses at 500 Hz (e-Series 5.11) and 125 Hz (CB3 3.15),
  60 s each (``RAESS_BENCH_QUICK=1``: 10 s), against the cycle period and against a bare cycle measured
  on the same connections just before (read the robot state, drain the bus, heartbeat, servoL of a fixed
  pose: what any cycle costs before fixtures, estimate and policy);
* latency from a tracker frame (its measurement time in the world: the NDI simulator's frame clock, on
  the same monotonic clock as the host) to the first servoL that used it (``frame`` in the loop's servoL
  record), against the tracker frame period;
* tracking error of the ``tracking`` scenario (its runner and its ``summary.json``) against paper 1
  Table 4's means (1.6 / 2.1 / 0.8 mm) and our aim (< 0.5 mm per axis).

Benchmarks measure and print; they assert nothing (tests do).
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raess.config import Config, load_config, validate

ROBOT_HOSTS = {"5.11": "127.0.0.71", "3.15": "127.0.0.72"}  # ur-rtde fixes ports: one loopback address each
TRACKING_HOST = "127.0.0.73"
AIM_MM = 0.5  # the tracking aim: a mean below 0.5 mm per axis


def _quick() -> bool:
    return os.environ.get("RAESS_BENCH_QUICK") == "1"


def config_for(controller: str) -> Config:
    """The configuration with ``robot.controller`` overridden (validated like the file)."""
    cfg = load_config()
    data = copy.deepcopy(dict(cfg))
    data["robot"] = {**data["robot"], "controller": controller}
    return validate(data, cfg.source)


@dataclass
class LoopRun:
    controller: str
    period_s: float
    seconds: float
    compute_s: np.ndarray  # per cycle while following
    following_cycles: int
    bare_s: np.ndarray  # per bare cycle
    latency_s: np.ndarray  # tracker frame -> first servoL using it
    frame_period_s: float
    modes: dict[str, float]  # share of the following run's time per mode (and reason), from the loop record
    worst: list[dict]  # the slowest cycles' deadline-miss records (where their time went), slowest first
    command_wait_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # robot command: posted -> started
    command_run_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # ... started -> ended (ur-rtde's spin)
    commands_replaced: int = 0  # superseded before they ran (the newest command wins)


def _bare_cycles(runtime, seconds: float) -> np.ndarray:
    """The baseline: per cycle, read the robot state, drain the bus, heartbeat at 50 Hz, servoL a fixed pose --
    run by the loop's own thread in place of its cycles (ControlLoop.bare_cycle), as a user's loop would."""
    loop = runtime.loop

    def bare() -> np.ndarray:
        pose = loop.robot.read().tcp_pose.copy()
        out: list[float] = []
        t0, k = time.monotonic(), 0
        while time.monotonic() - t0 < seconds:
            out.append(loop.bare_cycle(pose))
            k += 1
            time.sleep(max(t0 + k * loop.period - time.monotonic(), 0.0002))
        return np.array(out)  # the loop's next cycle holds or follows, as it decides

    return runtime.call(bare, timeout=seconds + 10.0)


def frame_latencies(commands: Path, frame0_monotonic: float, frame_rate_hz: float) -> np.ndarray:
    """Seconds from each tracker frame's measurement to the first servoL whose record names it."""
    seen: set[int] = set()
    out = []
    for line in commands.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        frame = rec.get("frame")
        if rec.get("cmd") != "servoL" or frame is None or frame in seen:
            continue
        seen.add(frame)
        out.append(rec["t"] - (frame0_monotonic + frame / frame_rate_hz))
    return np.array(out)


def worst_cycles(commands: Path, t0: float, t1: float, n: int = 3) -> list[dict]:
    """The ``n`` slowest cycles in [t0, t1] (loop clock), from the loop's deadline-miss records."""
    misses = []
    for line in commands.read_text().splitlines():
        if '"deadline_miss"' in line:
            with contextlib.suppress(json.JSONDecodeError):
                rec = json.loads(line)
                if t0 <= rec["t"] <= t1:
                    misses.append(rec)
    return sorted(misses, key=lambda r: -r["compute_s"])[:n]


def mode_shares(commands: Path, t0: float, t1: float) -> dict[str, float]:
    """Share of [t0, t1] (loop clock) spent in each mode, from the loop's recorded mode changes."""
    changes: list[tuple[float, str]] = []
    for line in commands.read_text().splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            rec = json.loads(line)
            if rec.get("event") == "mode":
                changes.append((rec["t"], f"{rec['mode']} ({rec['reason']})"))
    shares: dict[str, float] = {}
    for (ta, name), (tb, _) in zip(changes, [*changes[1:], (t1, "")], strict=True):
        a, b = max(ta, t0), min(tb, t1)
        if b > a:
            shares[name] = shares.get(name, 0.0) + (b - a) / (t1 - t0)
    return shares


def run_following(controller: str, seconds: float, root: Path, bare_seconds: float = 3.0, attempts: int = 3) -> LoopRun:
    """Prepare a host on a fresh world at ``controller``'s rate, measure the bare cycle, then follow.

    The preparation (registration moves) is retried on a fresh world: on a shared, loaded machine a stalled
    world or host is a (correct) safeguard / HOST_LOST stop, which is not what this bench measures."""
    from raess.procedures.service import ProcedureError
    from raess.runner import WorldError

    for attempt in range(1, attempts + 1):
        try:
            return _run_following(controller, seconds, root / f"attempt-{attempt}", bare_seconds)
        except (ProcedureError, WorldError) as exc:
            if attempt == attempts:
                raise
            _say_retry(attempt, attempts, exc)
    raise AssertionError("unreachable")


def _say_retry(attempt: int, attempts: int, exc: Exception) -> None:
    """A retried preparation is said, not hidden: it is a stop the machine's load caused, and worth seeing."""
    print(f"  preparation {attempt}/{attempts} stopped ({exc}); again on a fresh world", file=sys.stderr, flush=True)


def _run_following(controller: str, seconds: float, root: Path, bare_seconds: float) -> LoopRun:
    from raess_sim.world.control import ControlClient

    from raess.runner import WorldHandle
    from raess.scenarios.runner import SCENARIOS, close_runtime, prepare_host
    from raess.session import Session

    cfg = config_for(controller)
    session = Session.create(root, name=f"loop-{controller}")
    world = ctl = runtime = None
    try:
        world = WorldHandle(session.dir / "world", extra=["--host", ROBOT_HOSTS[controller], "--version", controller])
        ctl = ControlClient(world.endpoints["control"])
        runtime = prepare_host(cfg, world.endpoints, session, ctl, True, log=lambda m: None)
        # the hand and the pedal first: the bare cycles then run straight into the loop, with no gap in the
        # host heartbeat (a world-control call can take > 100 ms on a loaded machine: a correct HOST_LOST)
        ctl.call("scenario", name=SCENARIOS["tracking"].hand)
        ctl.call("pedal", which="left", pressed=True)
        bare = _bare_cycles(runtime, bare_seconds)
        n0 = len(runtime.loop.stats.compute_s)
        cmds = runtime.robot.commands
        c0, r0 = len(cmds.timings), cmds.replaced
        t_follow = time.monotonic()
        runtime.run(seconds)
        t_end = time.monotonic()
        compute = np.array(runtime.loop.stats.compute_s[n0:])
        timings = list(cmds.timings)[c0:]
        replaced = cmds.replaced - r0
        ctl.call("pedal", which="left", pressed=False)
        runtime.run(0.3)
        period = runtime.loop.period
    finally:
        if runtime is not None:
            close_runtime(runtime)
        if ctl is not None:
            ctl.close()
        if world is not None:
            world.stop()
        session.close()
    commands = session.dir / "commands.jsonl"
    following = sum('"cmd": "servoL"' in x for x in commands.read_text().splitlines())
    trk = cfg["tracker"]
    lat = frame_latencies(commands, world.endpoints["tracker"]["frame0_monotonic"], trk["frame_rate_hz"])
    modes = mode_shares(commands, t_follow, t_end)
    worst = worst_cycles(commands, t_follow, t_end)
    return LoopRun(controller, period, seconds, compute, following, bare, lat, 1.0 / trk["pose_rate_hz"], modes,
                   worst, np.array([t.wait_s for t in timings]), np.array([t.run_s for t in timings]),
                   replaced)  # fmt: skip


def _ms(x: float) -> str:
    return f"{x * 1e3:.3f} ms"


def loop_lines(r: LoopRun) -> list[str]:
    rate = round(1 / r.period_s)
    p50, p99 = np.percentile(r.compute_s, [50, 99])
    b50, b99 = np.percentile(r.bare_s, [50, 99])
    misses = int((r.compute_s > r.period_s).sum())
    out = [
        f"loop {rate} Hz (controller {r.controller}), following the tracking hand {r.seconds:.0f} s: "
        f"{len(r.compute_s)} cycles ({r.following_cycles} servoL in the session); "
        f"compute p50 {_ms(p50)}, p99 {_ms(p99)}, max {_ms(r.compute_s.max())}; "
        f"deadline misses {misses} ({100 * misses / len(r.compute_s):.2f} %)",
        f"loop {rate} Hz: ratio p99 / cycle period {_ms(r.period_s)}: {p99 / r.period_s:.2f}; "
        f"ratio p99 / bare cycle p99 {_ms(b99)} (read + drain + heartbeat + servoL, p50 {_ms(b50)}): "
        f"{p99 / b99:.2f}",
    ]
    if r.worst:
        out.append(
            f"loop {rate} Hz: slowest cycles (phases in ms) "
            + "; ".join(f"{w['compute_s'] * 1e3:.1f} ms {w['phases_ms']}" for w in r.worst)
        )
    if len(r.command_run_s):
        w50, w99 = np.percentile(r.command_wait_s, [50, 99])
        x50, x99 = np.percentile(r.command_run_s, [50, 99])
        out.append(
            f"loop {rate} Hz: robot commands in their own process: {len(r.command_run_s)} run, "
            f"{r.commands_replaced} replaced by a newer one; posted -> started p50 {_ms(w50)}, p99 {_ms(w99)}; "
            f"ur-rtde call p50 {_ms(x50)}, p99 {_ms(x99)}, max {_ms(r.command_run_s.max())}"
        )
    held = {k: v for k, v in r.modes.items() if not k.startswith("FOLLOW")}
    if held:
        out.append(
            f"loop {rate} Hz: pedal held, yet not following for "
            + ", ".join(f"{100 * v:.0f} % ({k})" for k, v in sorted(held.items(), key=lambda kv: -kv[1]))
        )
    if len(r.latency_s):
        l50, l99 = np.percentile(r.latency_s, [50, 99])
        out.append(
            f"tracker frame -> first servoL using it at {rate} Hz ({len(r.latency_s)} frames): p50 {_ms(l50)}, "
            f"p99 {_ms(l99)}, max {_ms(r.latency_s.max())}; ratio p50 / frame period {_ms(r.frame_period_s)}: "
            f"{l50 / r.frame_period_s:.2f}, p99: {l99 / r.frame_period_s:.2f}"
        )
    else:
        out.append(f"tracker frame -> servoL at {rate} Hz: no servoL named a tracker frame (loop record)")
    return out


def bench_loop() -> list[str]:
    """Loop compute, deadline misses and tracker-frame latency at 500 Hz and 125 Hz."""
    seconds = 10.0 if _quick() else 60.0
    out: list[str] = []
    with tempfile.TemporaryDirectory(prefix="raess-bench-") as tmp:
        for controller in ("5.11", "3.15"):
            out += loop_lines(run_following(controller, seconds, Path(tmp)))
    return out


def bench_tracking_error() -> list[str]:
    """The ``tracking`` scenario's Table 4 statistics (its runner and summary.json) against the paper's means."""
    from raess.procedures.service import ProcedureError
    from raess.runner import WorldError
    from raess.scenarios.report import PAPER_TABLE4_MEAN_MM
    from raess.scenarios.runner import run_scenario

    quick = _quick()
    with tempfile.TemporaryDirectory(prefix="raess-bench-") as tmp:
        for attempt in (1, 2, 3):  # a fresh world when the preparation was stopped (see run_following)
            try:
                with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet):  # the runner's progress
                    root = Path(tmp) / f"attempt-{attempt}"
                    out = run_scenario("tracking", root / "report", quick, str(root / "sessions"), TRACKING_HOST)
                break
            except (ProcedureError, WorldError) as exc:
                if attempt == 3:
                    raise
                _say_retry(attempt, 3, exc)
        summary = json.loads((out / "summary.json").read_text())
    stats = summary["tracking_error_mm"]
    means = {a: stats[a]["mean"] for a in "xyz"}
    ratios = "/".join(f"{means[a] / PAPER_TABLE4_MEAN_MM[a]:.2f}" for a in "xyz")
    missed = [a for a in "xyz" if means[a] >= AIM_MM]
    return [
        f"tracking error (scenario tracking{' --quick' if quick else ''}, Table 4): mean |e| x/y/z "
        + "/".join(f"{means[a]:.3f}" for a in "xyz")
        + " mm, max "
        + "/".join(f"{stats[a]['max']:.3f}" for a in "xyz")
        + f" mm; ratio to the paper's means 1.6/2.1/0.8 mm: {ratios}; "
        + f"aim < {AIM_MM} mm per axis: {'met' if not missed else 'not met on ' + ','.join(missed)}"
    ]
