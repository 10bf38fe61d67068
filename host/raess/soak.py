"""``raess soak``: the whole simulated OR, round after round, for minutes; every heartbeat gap, cycle time,
deadline miss and stop recorded, judged and drawn (``docs/control-loop.md``, "Soak").

A round is what a lab does with the system: a fresh world and firmware (whose power-on stop is latched),
bring-up (power-on clear, hand-eye registration, rim trace and nostril fit, all through the one loop), then
following the simulated surgeon's hand with pedal cycles (the left pedal pressed, the hand followed, the
pedal released), a lens cleaning (right pedal) in each cycle. ``--bring-ups N`` repeats only bring-up and
the first following. Nothing is injected: every stop is unplanned, and a round that stops ends there,
with the stop's reason and the longest heartbeat gap before it. A stop is never cleared, nor the round run
again.

The report (``--out DIR``): ``summary.json`` (``unplanned_stops``, ``max_heartbeat_gap_ms``, cycle
compute, deadline misses, the slowest cycle and where its time went, per round), ``README.md`` and
histograms of the heartbeat gaps and the cycle compute (``soak.png``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from raess.heartbeat import recorded_gaps_ms
from raess.scenarios.runner import HAND_AT_START_S

SOAK_HOST = "127.0.0.81"  # ur-rtde fixes its ports: a loopback address of its own
CONTROLLERS = {125: "3.15", 500: "5.11"}
HEARTBEAT_GATE_MS = 40.0  # the host's longest heartbeat gap (the firmware stops at 100 ms)
PEDAL_HELD_S = 6.0
PEDAL_UP_S = 1.0
CLEANING_BUDGET_S = 30.0


@dataclass
class RoundResult:
    index: int
    session: str
    bring_up_s: float = 0.0
    following_s: float = 0.0
    pedal_cycles: int = 0
    cleanings: int = 0
    stops: list[dict[str, Any]] = field(default_factory=list)  # unplanned: mode STOPPED after the power-on clear
    error: str | None = None
    heartbeat_gaps_ms: list[float] = field(default_factory=list)
    compute_ms: list[float] = field(default_factory=list)
    cycles: int = 0
    deadline_misses: int = 0
    slowest: dict[str, Any] | None = None
    statuses: dict[str, int] = field(default_factory=dict)  # status name -> cycles entered


def loop_record(session: Path) -> tuple[list[dict[str, Any]], dict[str, Any] | None, dict[str, int]]:
    """From the loop's record: the unplanned stops (STOPPED after the first decision that was not), the
    slowest deadline miss, and how often each status was entered."""
    stops, slowest, statuses, started = [], None, {}, False
    path = session / "commands.jsonl"
    if not path.exists():
        return stops, slowest, statuses
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a torn last line
        if rec.get("event") == "mode":
            statuses[rec.get("status_name", "?")] = statuses.get(rec.get("status_name", "?"), 0) + 1
            if rec["mode"] != "STOPPED":
                started = True
            elif started:
                stops.append({"t": rec["t"], "cycle": rec.get("cycle"), "status": rec.get("status_name"),
                              "reason": rec["reason"]})  # fmt: skip
        elif rec.get("event") == "deadline_miss" and (slowest is None or rec["compute_s"] > slowest["compute_s"]):
            slowest = rec
    return stops, slowest, statuses


def _exercise(runtime: Any, ctl: Any, until: float, result: RoundResult, log: Any) -> None:
    """Pedal cycles with a lens cleaning each, following the wandering hand, until ``until`` (monotonic)."""
    from raess.control.modes import Mode

    ctl.call("scenario", name="wander")
    runtime.run(HAND_AT_START_S)  # the hand at its trajectory's start before the pedal goes down
    t0 = time.monotonic()
    while True:
        ctl.call("pedal", which="left", pressed=True)
        runtime.run(min(PEDAL_HELD_S, max(0.5, until - time.monotonic())))
        if runtime.stopped:
            return
        if time.monotonic() < until:
            ctl.call("pedal", which="right", pressed=True)
            runtime.run(0.2)
            ctl.call("pedal", which="right", pressed=False)
            end = time.monotonic() + CLEANING_BUDGET_S
            runtime.run(1.0)
            runtime.run(CLEANING_BUDGET_S, should_stop=lambda: runtime.loop.mode is not Mode.CLEANING)
            if runtime.loop.mode is Mode.CLEANING or time.monotonic() > end:
                raise RuntimeError(f"lens cleaning did not end in {CLEANING_BUDGET_S:.0f} s")
            result.cleanings += 1
        ctl.call("pedal", which="left", pressed=False)
        runtime.run(PEDAL_UP_S)
        result.pedal_cycles += 1
        if runtime.stopped or time.monotonic() >= until:
            break
    result.following_s = time.monotonic() - t0
    log(f"  {result.pedal_cycles} pedal cycles, {result.cleanings} cleanings in {result.following_s:.0f} s")


def run_round(index: int, root: Path, controller: str, until: float | None, log: Any) -> RoundResult:
    """One round on a fresh world; ``until`` None: bring-up and a short following only."""
    from raess_sim.world.control import ControlClient

    from raess.bench_loop import config_for
    from raess.runner import WorldHandle
    from raess.scenarios.runner import prepare_host
    from raess.session import Session

    cfg = config_for(controller)
    session = Session.create(root / "sessions", name=f"round-{index:03d}")
    result = RoundResult(index, str(session.dir))
    world = ctl = runtime = None
    try:
        world = WorldHandle(session.dir / "world", extra=["--host", SOAK_HOST, "--version", controller])
        ctl = ControlClient(world.endpoints["control"])
        t0 = time.monotonic()
        runtime = prepare_host(cfg, world.endpoints, session, ctl, True, log=lambda m: None)
        result.bring_up_s = time.monotonic() - t0
        log(f"round {index}: bring-up in {result.bring_up_s:.1f} s")
        if until is None:
            ctl.call("scenario", name="wander")
            runtime.run(HAND_AT_START_S)
            ctl.call("pedal", which="left", pressed=True)
            runtime.run(2.0)
            ctl.call("pedal", which="left", pressed=False)
            runtime.run(0.3)
        else:
            _exercise(runtime, ctl, until, result, log)
        result.cycles, result.deadline_misses = runtime.loop.stats.cycles, runtime.loop.stats.deadline_misses
        result.compute_ms = [round(c * 1000, 4) for c in runtime.loop.stats.compute_s]
    except Exception as exc:  # a stop or a failure in bring-up is this round's result, never retried
        result.error = f"{type(exc).__name__}: {exc}"
        log(f"round {index}: {result.error}")
    finally:
        if runtime is not None:
            runtime.close()
        if ctl is not None:
            ctl.close()
        if world is not None:
            world.stop()
        session.close()
    result.heartbeat_gaps_ms = recorded_gaps_ms(session.dir).round(2).tolist()
    result.stops, result.slowest, result.statuses = loop_record(session.dir)
    return result


def soak(minutes: float | None, rate: int, out: Path, bring_ups: int | None = None, log: Any = print) -> dict:
    from raess.realtime import normal_scheduling, scheduling_restored

    out.mkdir(parents=True, exist_ok=True)
    controller = CONTROLLERS[rate]
    rounds: list[RoundResult] = []
    t_start = time.monotonic()
    end = None if minutes is None else t_start + 60.0 * minutes
    with scheduling_restored():
        while True:
            k = len(rounds)
            if bring_ups is not None and k >= bring_ups:
                break
            if end is not None and k and time.monotonic() >= end:
                break
            r = run_round(k, out, controller, None if bring_ups is not None else end, log)
            rounds.append(r)
            normal_scheduling()  # the analysis between rounds is batch work (raess.realtime)
            if r.error or r.stops:
                why = r.error or r.stops[0]["reason"]
                gap = max(r.heartbeat_gaps_ms, default=0.0)
                log(f"round {k}: unplanned stop ({why}); longest heartbeat gap {gap:.1f} ms")
    summary = summarise(rounds, minutes, rate, bring_ups, time.monotonic() - t_start)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "rounds.json").write_text(json.dumps([asdict(r) for r in rounds]))
    draw(rounds, out / "soak.png", rate)
    (out / "README.md").write_text(readme(summary))
    return summary


def summarise(
    rounds: list[RoundResult], minutes: float | None, rate: int, bring_ups: int | None, wall_s: float
) -> dict:
    gaps = np.concatenate([np.array(r.heartbeat_gaps_ms) for r in rounds]) if rounds else np.zeros(0)
    comp = np.concatenate([np.array(r.compute_ms) for r in rounds]) if rounds else np.zeros(0)
    unplanned = sum(len(r.stops) + (1 if r.error and not r.stops else 0) for r in rounds)
    slow = [r.slowest for r in rounds if r.slowest]
    slowest = max(slow, key=lambda s: s["compute_s"]) if slow else None
    period_ms = 1000.0 / rate
    return {
        "minutes": minutes, "bring_ups_requested": bring_ups, "rate_hz": rate, "wall_s": round(wall_s, 1),
        "rounds": len(rounds), "bring_ups_ok": sum(r.error is None for r in rounds),
        "unplanned_stops": unplanned,
        "stops": [{"round": r.index, **s} for r in rounds for s in r.stops]
        + [{"round": r.index, "error": r.error} for r in rounds if r.error],
        "max_heartbeat_gap_ms": round(float(gaps.max()), 2) if len(gaps) else None,
        "heartbeat_gap_p99_ms": round(float(np.percentile(gaps, 99)), 2) if len(gaps) else None,
        "heartbeat_gate_ms": HEARTBEAT_GATE_MS,
        "cycles": int(sum(r.cycles for r in rounds)),
        "deadline_misses": int(sum(r.deadline_misses for r in rounds)),
        "compute_p50_ms": round(float(np.percentile(comp, 50)), 4) if len(comp) else None,
        "compute_p99_ms": round(float(np.percentile(comp, 99)), 4) if len(comp) else None,
        "compute_max_ms": round(float(comp.max()), 3) if len(comp) else None,
        "period_ms": period_ms,
        "slowest_cycle": slowest,
        "pedal_cycles": sum(r.pedal_cycles for r in rounds),
        "cleanings": sum(r.cleanings for r in rounds),
        "per_round": [{"round": r.index, "bring_up_s": round(r.bring_up_s, 1), "following_s": round(r.following_s, 1),
                       "max_heartbeat_gap_ms": max(r.heartbeat_gaps_ms, default=None), "cycles": r.cycles,
                       "deadline_misses": r.deadline_misses, "stops": len(r.stops), "error": r.error,
                       "session": r.session} for r in rounds],
    }  # fmt: skip


def draw(rounds: list[RoundResult], path: Path, rate: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gaps = np.concatenate([np.array(r.heartbeat_gaps_ms) for r in rounds]) if rounds else np.zeros(0)
    comp = np.concatenate([np.array(r.compute_ms) for r in rounds]) if rounds else np.zeros(0)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    if len(gaps):
        a.hist(gaps, bins=80, log=True)
    a.axvline(HEARTBEAT_GATE_MS, color="tab:orange", ls="--", label=f"gate {HEARTBEAT_GATE_MS:g} ms")
    a.axvline(100.0, color="tab:red", ls="--", label="firmware host timeout 100 ms")
    a.set_xlabel("host heartbeat gap (ms)")
    a.set_ylabel("count")
    a.legend()
    if len(comp):
        b.hist(comp, bins=100, log=True)
    b.axvline(1000.0 / rate, color="tab:red", ls="--", label=f"period {1000.0 / rate:g} ms")
    b.set_xlabel("cycle compute, wake-up to command posted (ms)")
    b.legend()
    fig.suptitle(f"soak at {rate} Hz: {len(rounds)} rounds")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def readme(s: dict) -> str:
    lines = [f"# Soak at {s['rate_hz']} Hz", "",
             f"{s['rounds']} rounds in {s['wall_s']:.0f} s; unplanned stops: **{s['unplanned_stops']}**; "
             f"longest heartbeat gap {s['max_heartbeat_gap_ms']} ms (gate {s['heartbeat_gate_ms']:g} ms, p99 "
             f"{s['heartbeat_gap_p99_ms']} ms); {s['cycles']} cycles, {s['deadline_misses']} deadline misses; "
             f"compute p50 {s['compute_p50_ms']} ms, p99 {s['compute_p99_ms']} ms, max {s['compute_max_ms']} ms.",
             "", "![heartbeat gaps and cycle compute](soak.png)", ""]  # fmt: skip
    if s["slowest_cycle"]:
        lines += [f"Slowest cycle: {s['slowest_cycle']['compute_s'] * 1000:.2f} ms, phases (ms) "
                  f"{s['slowest_cycle'].get('phases_ms')}.", ""]  # fmt: skip
    for st in s["stops"]:
        lines.append(f"- round {st['round']}: {st.get('reason') or st.get('error')}")
    return "\n".join(lines) + "\n"


def add_arguments(ap: argparse.ArgumentParser) -> None:
    group = ap.add_mutually_exclusive_group()
    group.add_argument("--minutes", type=float, help="run rounds for this long (default 2)")
    group.add_argument("--bring-ups", type=int, help="repeat only bring-up (and a short following) this often")
    ap.add_argument("--rate", type=int, choices=sorted(CONTROLLERS), default=125, help="the loop's rate (Hz)")
    ap.add_argument("--out", type=Path, default=Path("build/soak"), help="the report's folder")


def run(a: argparse.Namespace) -> int:
    """Exit status 1 on any unplanned stop."""
    minutes = a.minutes if a.minutes is not None or a.bring_ups is not None else 2.0
    if minutes is not None and not (np.isfinite(minutes) and minutes > 0):
        raise SystemExit(f"raess soak: --minutes must be a positive number, got {minutes}")
    if a.bring_ups is not None and a.bring_ups < 1:
        raise SystemExit(f"raess soak: --bring-ups must be at least 1, got {a.bring_ups}")
    s = soak(minutes, a.rate, a.out, a.bring_ups, log=lambda m: print(m, flush=True))
    print(readme(s).splitlines()[2])
    print(f"soak: report in {a.out}")
    with contextlib.suppress(BrokenPipeError):
        sys.stdout.flush()
    return 1 if s["unplanned_stops"] else 0
