"""End-to-end stop reaction times (in ``make bench``), on the world's own record.

The simulated OR of the mode tests (:mod:`raess.scenarios.operating_room`: world, native firmware, the host in
its own process), following the ``wander`` hand; each fault injected several times (``RAESS_BENCH_QUICK=1``:
twice) and timed on one clock (world events and the host's bus log both carry the machine's monotonic time):

* force >= eps_H -> the firmware's STOP frame (host bus log) -> the loop's STOP decision (its record,
  ``commands.jsonl``) -> run permit low (world) -> robot at rest (``RAESS_BENCH_QUICK=1``: 3 injections;
  the full run 50);
* tracker loss (instrument marker hidden) -> robot at rest;
* firmware killed -> run permit low (sim-I/O stale) -> robot at rest;
* host killed -> the firmware's HOST_LOST (permit low) -> robot at rest.

Printed against the named baselines: a UR starts braking within 24 ms of a safety input (its own stop
figures), and a 30 ms watchdog. Benchmarks measure and print; they assert nothing (tests do).
"""

from __future__ import annotations

import json
import os
import signal
import tempfile
import time
from pathlib import Path

import numpy as np

from raess.replay import decode_log

ROBOT_HOST = "127.0.0.75"
UR_BRAKING_START_MS = 24.0  # UR: braking starts within 24 ms of a safety input
WATCHDOG_MS = 30.0  # a 30 ms hardware watchdog
FOLLOW_S = 2.5  # following (the wander hand moves from ~2 s on) before the fault
SETTLE_S = 1.5  # the record is read this long after the fault


def _quick() -> bool:
    return os.environ.get("RAESS_BENCH_QUICK") == "1"


def _wall_to_mono(session: Path) -> float:
    """wall - monotonic of the host's session (its events carry both)."""
    last = (session / "events.jsonl").read_text().splitlines()[-1]
    e = json.loads(last)
    return float(e["t"]) - float(e["mono"])


def _stop_frame_mono(session: Path, after_mono: float) -> float:
    """Monotonic time the host received the firmware's first STOP SafetyState after ``after_mono``."""
    off = _wall_to_mono(session)
    for msg, name, sig in decode_log(session / "bus.log"):
        late = msg.timestamp - off > after_mono
        if name == "SafetyState" and isinstance(sig, dict) and msg.is_rx and late and sig.get("State") == "STOP":
            return msg.timestamp - off
    return float("inf")


def _stop_decision_mono(session: Path, after_mono: float) -> float:
    """Monotonic time of the loop's first STOPPED decision after ``after_mono`` (its record's clock)."""
    for line in (session / "commands.jsonl").read_text().splitlines():
        if '"STOPPED"' not in line:
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if rec.get("event") == "mode" and rec["t"] > after_mono:
            return float(rec["t"])
    return float("inf")


def _permit_low_mono(rec, after_mono: float) -> float:
    for e in rec.world_events:
        if e.get("kind") == "permit" and e["value"] is False and float(e.get("mono", -1)) > after_mono:
            return float(e["mono"])
    return float("inf")


def _trial(orr, inject, permit: bool, frame: bool) -> dict[str, float]:
    """Following, then ``inject()`` (returns the fault's monotonic time); the reactions in ms: robot at rest,
    and with ``permit`` / ``frame`` the run permit low (world) / the firmware's STOP frame (host bus log)."""
    from raess.scenarios.world_record import rest_after

    orr.start_following()
    time.sleep(FOLLOW_S)
    t0 = inject()
    time.sleep(SETTLE_S)
    rec = orr.record()
    w0 = rec.world_time(t0)
    out = {"rest": rest_after(rec, w0, w0 + SETTLE_S - 0.1) * 1000.0}
    if permit:
        out["permit"] = (_permit_low_mono(rec, t0) - t0) * 1000.0
    if frame:
        out["frame"] = (_stop_frame_mono(orr.session, t0) - t0) * 1000.0
        out["decision"] = (_stop_decision_mono(orr.session, t0) - t0) * 1000.0
    return out


def _force(orr) -> float:
    orr.ctl.call("force", newtons=[0.0, 0.0, 1.5 * orr.allow.eps_high_n])
    ev = [e for e in orr.record().world_events if e.get("kind") == "extra_force" and e.get("newtons")]
    return float(ev[-1]["mono"])  # the world's own instant of the step


def _occlude(orr) -> float:
    orr.ctl.call("occlude", tool="instrument", seconds=SETTLE_S)
    ev = [e for e in orr.record().world_events if e.get("kind") == "occlude"]
    return float(ev[-1]["mono"])


def _kill_firmware(orr) -> float:
    pid = int(json.loads((orr.run_dir / "endpoints.json").read_text())["firmware"]["pid"])
    t = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    return t


def _kill_host(orr) -> float:
    t = time.monotonic()
    orr.host.send_signal(signal.SIGKILL)
    return t


def _line(name: str, values: list[float], baseline_ms: float, baseline: str) -> str:
    v = np.asarray([x for x in values if np.isfinite(x)])
    if not len(v):
        return f"{name:44s} not measured ({len(values)} trials)"
    p50, p99 = (float(x) for x in np.percentile(v, [50, 99]))
    return (f"{name:44s} p50 {p50:7.1f} ms  p99 {p99:7.1f} ms  max {v.max():7.1f} ms  (n={len(v)})  "
            f"{p50 / baseline_ms:5.2f}x {baseline}")  # fmt: skip


def bench_reactions() -> list[str]:
    from raess.scenarios.operating_room import operating_room

    n = 2 if _quick() else 5
    n_force = 3 if _quick() else 50
    res: dict[str, list[dict[str, float]]] = {"force": [], "tracker": [], "firmware": [], "host": []}
    with tempfile.TemporaryDirectory(prefix="raess-bench-reactions-") as tmp:
        with operating_room(Path(tmp) / "a", ROBOT_HOST) as orr:
            for _ in range(n_force):
                res["force"].append(_trial(orr, lambda: _force(orr), permit=True, frame=True))
                orr.clear_stops()
            for _ in range(n):
                res["tracker"].append(_trial(orr, lambda: _occlude(orr), permit=False, frame=False))
            res["firmware"].append(_trial(orr, lambda: _kill_firmware(orr), permit=True, frame=False))
        with operating_room(Path(tmp) / "b", ROBOT_HOST) as orr:
            res["host"].append(_trial(orr, lambda: _kill_host(orr), permit=True, frame=False))

    def col(kind: str, key: str) -> list[float]:
        return [r.get(key, float("inf")) for r in res[kind]]

    ur, wd = (UR_BRAKING_START_MS, "UR braking start 24 ms"), (WATCHDOG_MS, "watchdog 30 ms")
    return [
        _line("force >= eps_H -> STOP frame (host rx)", col("force", "frame"), *wd),
        _line("force >= eps_H -> the loop's STOP decision", col("force", "decision"), *wd),
        _line("force >= eps_H -> run permit low", col("force", "permit"), *ur),
        _line("force >= eps_H -> robot at rest", col("force", "rest"), *ur),
        _line("tracker loss -> robot at rest", col("tracker", "rest"), *ur),
        _line("firmware killed -> run permit low", col("firmware", "permit"), *wd),
        _line("firmware killed -> robot at rest", col("firmware", "rest"), *ur),
        _line("host killed -> run permit low (HOST_LOST)", col("host", "permit"), *wd),
        _line("host killed -> robot at rest", col("host", "rest"), *ur),
    ]
