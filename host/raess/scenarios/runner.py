"""``raess run --scenario NAME --report DIR``: a paper experiment on the whole simulated OR, headless.

The world process plays the surgeon (hand motion, pedals) through its control socket; the host does
what it would do in a lab: clear the power-on stop, register the tracker to the robot by hand-eye
calibration, fit the nostril circle from traced rim points, build the fixtures, then follow. The report
is computed afterwards from the session directory alone (:mod:`raess.scenarios.report`).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from raess.config import load_config
from raess.control.runtime import Devices, HostRuntime
from raess.fixtures import FixtureSet
from raess.fixtures.factory import build_fixtures
from raess.procedures.nostril import collect_rim, fit_nostril
from raess.procedures.registration import register_tracker
from raess.procedures.service import ProcedureError, Service
from raess.runner import WorldHandle
from raess.session import Session
from raess.tracking.policy import FollowPolicy

HAND_AT_START_S = 0.5  # the tracker's and the estimate's frames to take the hand's jump to its start


@dataclass(frozen=True)
class Scenario:
    name: str
    hand: str  # the world's hand trajectory while following
    follow_s: float
    follow_quick_s: float
    description: str
    # paper 1 Fig. 10 / Table 4 is "a tracking experiment without the virtual fixtures constraints": there the
    # hyperboloid is left out (the force layer stays: it is a safety layer, not a virtual fixture)
    hyperboloid: bool = True


SCENARIOS = {
    "fixture-position": Scenario("fixture-position", "idle", 14.0, 8.0, "paper 1 Fig. 9: speed across the buffer"),
    "fixture-orientation": Scenario(
        "fixture-orientation", "idle", 16.0, 11.0, "paper 1 Fig. 8: angular speed against the angle constraint"
    ),
    "registration": Scenario("registration", "idle", 0.0, 0.0, "paper 1 Fig. 11: registration over placements"),
    "tracking": Scenario(
        "tracking", "wander", 30.0, 8.0, "paper 1 Fig. 10 / Table 4: free-space following", hyperboloid=False
    ),
    "tracking-in-fixture": Scenario(
        "tracking-in-fixture", "explore", 21.0, 8.0, "paper 1 Fig. 12: following inside the hyperboloid"
    ),
    # planned-path execution (raess.scenarios.planned_path runs it, duration set by the path)
    "planned-path": Scenario("planned-path", "idle", 0.0, 0.0, "paper 2 C->D: a planned path executed"),
}


def make_roms(directory: Path, tools: list[str]) -> list[str]:
    """Tool definition files for the tracker client (the simulator maps tools by load order)."""
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for i, name in enumerate(tools):
        p = directory / f"{name}.rom"
        p.write_bytes(bytes((i * 31 + k) % 256 for k in range(256)))
        out.append(str(p))
    return out


def prepare_host(
    cfg,
    endpoints: dict,
    session: Session,
    ctl,
    quick: bool,
    log=print,
    hyperboloid: bool = True,
    halt_on_stop: bool = True,
) -> HostRuntime:
    """What a host does before it follows, all of it through its running control loop: clear the power-on
    stop, register (hand-eye), fit the nostril, then set following up.

    ``ctl`` is the world's control socket: the simulated surgeon holds the left pedal while the robot moves
    to the hand-eye poses and traces the rim; with real devices (``ctl`` None) the surgeon does both.
    ``halt_on_stop``: a stop during bring-up ends it with the reason (scenarios); otherwise bring-up waits
    for the operator's clear and resumes at the step it halted at (the host at the console).
    """
    from raess.gc_pauses import PauseMeter, freeze_for_realtime
    from raess.realtime import host_placement

    # this thread and every thread it starts on the loop's CPU at normal priority (raess.realtime)
    session.event("cpu", text=f"host threads: {host_placement()}")
    # no full collection over the caller's heap while the loop runs (raess.gc_pauses): one stops every thread
    freeze_for_realtime()
    pauses = PauseMeter()  # the collections before the loop's first cycle, recorded by the loop
    try:
        devices = Devices.open(cfg, endpoints, session, make_roms(session.dir / "roms", cfg["tracker"]["tools"]))
    except BaseException:
        pauses.close()
        raise
    runtime = None
    try:
        runtime = HostRuntime(cfg, devices, session)
        runtime.preparation_pauses = pauses
        runtime.start()
        try:
            bring_up(runtime, ctl, quick, log, hyperboloid, halt_on_stop)
        except ProcedureError as exc:
            from raess.heartbeat import longest_gap_text

            raise type(exc)(f"{exc}; {longest_gap_text(session.dir)}") from None
    except BaseException:
        if runtime is not None:
            runtime.close()
        else:
            for f in (pauses.close, devices.tracker.stop, devices.robot.close, devices.link.close):
                with contextlib.suppress(Exception):
                    f()
        raise
    return runtime


def bring_up(
    runtime: HostRuntime,
    ctl: Any,
    quick: bool,
    log: Callable[[str], None],
    hyperboloid: bool = True,
    halt_on_stop: bool = True,
) -> None:
    """Power-on clear -> hand-eye registration -> rim trace and nostril fit -> following set up."""
    from raess.geometry import rotvec_to_matrix

    cfg, session = runtime.cfg, runtime.session
    svc = Service(runtime, halt_on_stop=halt_on_stop)
    log("clearing the firmware's power-on stop")
    svc.clear_power_on_stop()
    log("registering tracker to robot (hand-eye)")
    if ctl is not None:
        ctl.call("pedal", which="left", pressed=True)  # the dead-man, held while the robot moves
    else:
        log("hold the left pedal: the robot moves to the hand-eye poses only while it is held")
    reg = register_tracker(svc, n_poses=8 if quick else 12)
    if ctl is not None:
        ctl.call("pedal", which="left", pressed=False)
    reg.save(session.dir / "registration.json")
    session.event("registration", fre_mm=reg.fre_mm, tre_mm=reg.tre_mm, residual_mm=reg.residual_mm)
    log(f"registration FRE {reg.fre_mm:.3f} mm; tracing the nostril rim")
    if ctl is not None:
        ctl.call("scenario", name="trace-rim")
    pts = collect_rim(svc, reg.robot_from_tracker, 6.5)
    tcp = svc.state().tcp_pose  # the scope points into the nose during the procedure
    into_nose = rotvec_to_matrix(tcp[3:]) @ np.array([0.0, 0.0, 1.0])
    circle = fit_nostril(pts, into_nose)
    session.event("nostril", centre_mm=circle.center_mm.tolist(), radius_mm=circle.radius_mm,
                  normal=circle.normal.tolist(), rms_mm=circle.rms_mm)  # fmt: skip
    fixtures: FixtureSet = build_fixtures(cfg, circle)
    if not hyperboloid:
        fixtures = FixtureSet([f for f in fixtures.fixtures if getattr(f, "name", "") != "hyperboloid"])
    session.event("fixtures", names=[getattr(f, "name", type(f).__name__) for f in fixtures.fixtures])
    hyp = next((f.geometry for f in fixtures.fixtures if getattr(f, "name", "") == "hyperboloid"), None)
    policy = FollowPolicy.from_config(cfg, runtime.loop.period, circle.center_mm, circle.normal, fixture=hyp)
    runtime.set_following(reg.robot_from_tracker, fixtures, policy, circle.normal)
    session.event("bringup_done")


def close_runtime(runtime: HostRuntime) -> None:
    runtime.close()


def _session_events(session: Session) -> list[dict[str, Any]]:
    import json

    return [json.loads(x) for x in (session.dir / "events.jsonl").read_text().splitlines() if x.strip()]


class StoppedBeforeExecution(RuntimeError):
    """The system stopped while the host prepared. No stop is cleared on the operator's behalf, so the run
    ends, recorded, with the stop's reason and the longest heartbeat gap; it is never run again."""


def refuse_if_stopped(runtime: HostRuntime, session: Session, log: Callable[[str], None]) -> None:
    """A stop latched while preparing ends the run with its reason (a report of a run that never moved would
    read as a result); the session keeps it as a ``refused`` event."""
    runtime.run(0.3)
    if runtime.loop.mode.value != "STOPPED":
        return
    from raess.heartbeat import longest_gap_text

    st = runtime.link.latest("SafetyState")
    reason = str(st.signals["Reason"]) if st else "NONE"
    gap = longest_gap_text(session.dir)
    session.event("refused", before="execution", reason=reason, text=runtime.loop.reason)
    log(f"the system stopped while preparing ({runtime.loop.reason}, {reason}; {gap}): not executing")
    raise StoppedBeforeExecution(
        f"the system is stopped before execution ({runtime.loop.reason}, {reason}; {gap}); not executing"
    )


def run_scenario(
    name: str, report_dir: Path | None, quick: bool, session_root: str = "sessions", robot_host: str | None = None
) -> Path:
    """Run scenario ``name``; ``robot_host``: a loopback address of its own (default: config robot.host).
    The host part runs real-time (:func:`prepare_host`); the caller gets its own scheduling back."""
    from raess.realtime import scheduling_restored

    with scheduling_restored():
        return _run_scenario(name, report_dir, quick, session_root, robot_host)


def _run_scenario(name: str, report_dir: Path | None, quick: bool, session_root: str, robot_host: str | None) -> Path:
    from raess_sim.world.control import ControlClient

    if name == "registration":
        from raess.scenarios.registration import run_registration

        return run_registration(report_dir, quick, session_root)
    if name == "planned-path":  # planned-path execution: its own runner
        from raess.scenarios.planned_path import run_planned_path

        return run_planned_path(report_dir, quick, session_root, robot_host)
    sc = SCENARIOS[name]
    cfg = load_config()
    session = Session.create(session_root)
    session.event("scenario", name=name, quick=quick)
    world = WorldHandle(session.dir / "world", extra=["--host", robot_host] if robot_host else None)
    ctl = ControlClient(world.endpoints["control"])
    runtime = None
    try:
        runtime = prepare_host(
            cfg,
            world.endpoints,
            session,
            ctl,
            quick,
            log=lambda m: print(f"[{name}] {m}", flush=True),
            hyperboloid=sc.hyperboloid,
        )
        if name == "fixture-position":
            from raess.scenarios.fixture_position import probe_policy

            nostril = next(e for e in _session_events(session) if e.get("kind") == "nostril")
            runtime.set_policy(probe_policy(np.array(nostril["centre_mm"]), np.array(nostril["normal"]),
                                            runtime.loop.period, cfg["fixture"]["v0_mm_s"]))  # fmt: skip
        if name == "fixture-orientation":
            from raess.scenarios.fixture_orientation import orientation_probe

            nostril = next(e for e in _session_events(session) if e.get("kind") == "nostril")
            runtime.set_policy(orientation_probe(np.array(nostril["centre_mm"]), np.array(nostril["normal"]),
                                                 runtime.loop.period, cfg))  # fmt: skip
        duration = sc.follow_quick_s if quick else sc.follow_s
        print(f"[{name}] following for {duration:.0f} s ({sc.description})", flush=True)
        ctl.call("scenario", name=sc.hand)
        # the hand moves to where its trajectory starts before the surgeon steps on the pedal: engaging
        # while the instrument jumps puts the hover point behind a jump above eps_DH, and the robot rightly
        # holds there (seen as a flaky 40 mm error in the quick tracking run, twice in CI with a 0.1 s wait)
        runtime.run(HAND_AT_START_S)
        refuse_if_stopped(runtime, session, lambda m: print(f"[{name}] {m}", flush=True))
        ctl.call("pedal", which="left", pressed=True)
        runtime.run(duration)
        ctl.call("pedal", which="left", pressed=False)
        runtime.run(0.5)
        if not runtime.loop.stats.cycles:
            raise RuntimeError("the control loop never ran")
        stats = runtime.loop.stats
        session.event("loop_stats", cycles=stats.cycles, deadline_misses=stats.deadline_misses)
    finally:
        if runtime is not None:
            close_runtime(runtime)
        ctl.close()
        world.stop()
        session.close()
    from raess.realtime import normal_scheduling
    from raess.scenarios.report import make_report

    normal_scheduling()  # the report is batch work (raess.realtime)

    out = report_dir or session.dir / "report"
    make_report(session.dir, out)
    return out
