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

from raess.config import Config, load_config
from raess.control.runtime import Devices, HostRuntime
from raess.fixtures import FixtureSet
from raess.fixtures.factory import build_fixtures
from raess.procedures.nostril import collect_rim, fit_nostril
from raess.procedures.registration import register_tracker
from raess.procedures.service import Service
from raess.runner import WorldHandle
from raess.session import Session
from raess.tracking.policy import FollowPolicy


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
    # planned-path execution (issue 7; raess.scenarios.planned_path runs it, duration set by the path)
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
    cfg, endpoints: dict, session: Session, ctl, quick: bool, log=print, hyperboloid: bool = True
) -> HostRuntime:
    """What a host does before it follows: clear the power-on stop, register (hand-eye), fit the nostril.

    ``ctl`` is the world's control socket (the simulated surgeon traces the rim); with real devices the
    surgeon does it by hand while the same code records.
    """
    from raess.gc_pauses import PauseMeter, freeze_for_realtime
    from raess.realtime import onto_loop_cpu, try_realtime

    # the procedures carry the heartbeat as much as the loop does: real-time, and on the loop's CPU (idle
    # until the loop runs; realtime.on_loop_cpu) from here on; the devices' threads start off it
    session.event("scheduling", text=try_realtime())
    session.event("cpu", text=onto_loop_cpu())
    # and no full collection over the caller's heap while they do (raess.gc_pauses): one stops every thread,
    # the keepalive's too, for as long as it walks -- in a CI test process, after hundreds of tests, the host
    # went quiet for 185 and 356 ms between two procedures (HOST_LOST before execution)
    freeze_for_realtime()
    pauses = PauseMeter()  # the collections that remain, recorded when the loop first runs (HostRuntime.run)
    try:
        devices = Devices.open(cfg, endpoints, session, make_roms(session.dir / "roms", cfg["tracker"]["tools"]))
    except BaseException:
        pauses.close()
        raise
    try:
        runtime = _prepare(cfg, devices, session, ctl, quick, log, hyperboloid)
    except BaseException:
        for f in (pauses.close, devices.tracker.stop, devices.robot.close, devices.link.close):
            with contextlib.suppress(Exception):
                f()
        raise
    runtime.preparation_pauses = pauses
    return runtime


def _prepare(
    cfg: Config,
    devices: Devices,
    session: Session,
    ctl: Any,
    quick: bool,
    log: Callable[[str], None],
    hyperboloid: bool = True,
) -> HostRuntime:
    svc = Service(devices.link, devices.robot, devices.tracker)
    log("clearing the firmware's power-on stop")
    svc.clear_power_on_stop()
    log("registering tracker to robot (hand-eye)")
    reg = register_tracker(svc, n_poses=8 if quick else 12)
    with svc.keepalive():
        reg.save(session.dir / "registration.json")
        session.event("registration", fre_mm=reg.fre_mm, tre_mm=reg.tre_mm, residual_mm=reg.residual_mm)
    log(f"registration FRE {reg.fre_mm:.3f} mm; tracing the nostril rim")
    ctl.call("scenario", name="trace-rim")
    pts = collect_rim(svc, reg.robot_from_tracker, 6.5)
    from raess.geometry import rotvec_to_matrix

    tcp = devices.robot.read().tcp_pose  # the scope points into the nose during the procedure
    into_nose = rotvec_to_matrix(tcp[3:]) @ np.array([0.0, 0.0, 1.0])
    # serviced from here until the runtime's loop (or a procedure) takes over: the caller's set-up between
    # this return and its first cycle (policy, world calls) must not go quiet for the host timeout (HOST_LOST)
    keep = contextlib.ExitStack()
    keep.enter_context(svc.keepalive())
    try:
        circle = fit_nostril(pts, into_nose)
        session.event("nostril", centre_mm=circle.center_mm.tolist(), radius_mm=circle.radius_mm,
                      normal=circle.normal.tolist(), rms_mm=circle.rms_mm)  # fmt: skip
        fixtures: FixtureSet = build_fixtures(cfg, circle)
        if not hyperboloid:
            fixtures = FixtureSet([f for f in fixtures.fixtures if getattr(f, "name", "") != "hyperboloid"])
        session.event("fixtures", names=[getattr(f, "name", type(f).__name__) for f in fixtures.fixtures])
        period = 1 / 125 if cfg["robot"]["controller"].startswith("3") else 1 / 500
        hyp = next((f.geometry for f in fixtures.fixtures if getattr(f, "name", "") == "hyperboloid"), None)
        policy = FollowPolicy.from_config(cfg, period, circle.center_mm, circle.normal, fixture=hyp)
        runtime = HostRuntime(cfg, devices, session, registration=reg.robot_from_tracker, fixtures=fixtures,
                              policy=policy, nasal_axis=circle.normal)  # fmt: skip
    except BaseException:
        keep.close()
        raise
    runtime.bridge(keep.close)
    return runtime


def close_runtime(runtime: HostRuntime) -> None:
    for f in (runtime.take_over, runtime.operator.close, runtime.loop.close, runtime.tracker.stop, runtime.robot.close,
              runtime.link.close):  # fmt: skip
        with contextlib.suppress(Exception):  # reach every device
            f()


def _session_events(session: Session) -> list[dict[str, Any]]:
    import json

    return [json.loads(x) for x in (session.dir / "events.jsonl").read_text().splitlines() if x.strip()]


class StoppedBeforeExecution(RuntimeError):
    """The system stopped while the host prepared (on a shared, loaded machine a stalled process is a correct
    HOST_LOST or safeguard stop). No stop is cleared on the operator's behalf, so the run ends, recorded."""


def refuse_if_stopped(runtime: HostRuntime, session: Session, log: Callable[[str], None]) -> None:
    """A stop latched while preparing ends the run with its reason (a report of a run that never moved would
    read as a result); the session keeps it as a ``refused`` event."""
    runtime.run(0.3)
    if runtime.loop.mode.value != "STOPPED":
        return
    st = runtime.link.latest("SafetyState")
    reason = str(st.signals["Reason"]) if st else "NONE"
    session.event("refused", before="execution", reason=reason, text=runtime.loop.reason)
    log(f"the system stopped while preparing ({runtime.loop.reason}, {reason}): not executing")
    raise StoppedBeforeExecution(
        f"the system is stopped before execution ({runtime.loop.reason}, {reason}); not executing"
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
    if name == "planned-path":  # issue 7: planned-path execution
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
            runtime.loop.policy = probe_policy(np.array(nostril["centre_mm"]), np.array(nostril["normal"]),
                                               runtime.loop.period, cfg["fixture"]["v0_mm_s"])  # fmt: skip
        if name == "fixture-orientation":
            from raess.scenarios.fixture_orientation import orientation_probe

            nostril = next(e for e in _session_events(session) if e.get("kind") == "nostril")
            runtime.loop.policy = orientation_probe(np.array(nostril["centre_mm"]), np.array(nostril["normal"]),
                                                    runtime.loop.period, cfg)  # fmt: skip
        duration = sc.follow_quick_s if quick else sc.follow_s
        print(f"[{name}] following for {duration:.0f} s ({sc.description})", flush=True)
        ctl.call("scenario", name=sc.hand)
        # the hand moves to where its trajectory starts before the surgeon steps on the pedal: engaging
        # while the instrument jumps puts the hover point behind a jump above eps_DH, and the robot rightly
        # holds there (seen as a flaky 40 mm error in the quick tracking run)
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
