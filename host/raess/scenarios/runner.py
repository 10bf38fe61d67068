"""``raess run --scenario NAME --report DIR``: a paper experiment on the whole simulated OR, headless.

The world process plays the surgeon (hand motion, pedals) through its control socket; the host does
what it would do in a lab: clear the power-on stop, register the tracker to the robot by hand-eye
calibration, fit the nostril circle from traced rim points, build the fixtures, then follow. The report
is computed afterwards from the session directory alone (:mod:`raess.scenarios.report`).
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raess.config import load_config
from raess.control.runtime import Devices, HostRuntime
from raess.fixtures import FixtureSet
from raess.fixtures.factory import build_fixtures
from raess.procedures.nostril import collect_rim, fit_nostril
from raess.procedures.registration import register_tracker
from raess.procedures.service import Service
from raess.runner import WorldHandle
from raess.session import Session
from raess.tracking.dead_zone import BandPassGate
from raess.tracking.policy import FollowPolicy
from raess.tracking.target import strategy_from_config


@dataclass(frozen=True)
class Scenario:
    name: str
    hand: str  # the world's hand trajectory while following
    follow_s: float
    follow_quick_s: float
    description: str


SCENARIOS = {
    "tracking": Scenario("tracking", "wander", 30.0, 8.0, "paper 1 Fig. 10 / Table 4: free-space following"),
    "tracking-in-fixture": Scenario(
        "tracking-in-fixture", "explore", 21.0, 8.0, "paper 1 Fig. 12: following inside the hyperboloid"
    ),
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


def run_scenario(name: str, report_dir: Path | None, quick: bool, session_root: str = "sessions") -> Path:
    from raess_sim.world.control import ControlClient

    sc = SCENARIOS[name]
    cfg = load_config()
    session = Session.create(session_root)
    session.event("scenario", name=name, quick=quick)
    world = WorldHandle(session.dir / "world")
    ctl = ControlClient(world.endpoints["control"])
    devices = None
    try:
        devices = Devices.open(cfg, world.endpoints, session, make_roms(session.dir / "roms", cfg["tracker"]["tools"]))
        svc = Service(devices.link, devices.robot, devices.tracker)
        print(f"[{name}] clearing the firmware's power-on stop", flush=True)
        svc.clear_power_on_stop()
        print(f"[{name}] registering tracker to robot (hand-eye)", flush=True)
        reg = register_tracker(svc, n_poses=8 if quick else 12)
        reg.save(session.dir / "registration.json")
        session.event("registration", fre_mm=reg.fre_mm, tre_mm=reg.tre_mm, residual_mm=reg.residual_mm)
        print(f"[{name}] registration FRE {reg.fre_mm:.3f} mm; tracing the nostril rim", flush=True)
        ctl.call("scenario", name="trace-rim")
        pts = collect_rim(svc, reg.robot_from_tracker, 6.5)
        scope_axis = devices.robot.read().tcp_pose  # the scope points into the nose during the procedure
        from raess.geometry import rotvec_to_matrix

        into_nose = rotvec_to_matrix(scope_axis[3:]) @ np.array([0.0, 0.0, 1.0])
        with svc.keepalive():
            circle = fit_nostril(pts, into_nose)
            session.event("nostril", centre_mm=circle.center_mm.tolist(), radius_mm=circle.radius_mm,
                          normal=circle.normal.tolist(), rms_mm=circle.rms_mm)  # fmt: skip
            fixtures: FixtureSet = build_fixtures(cfg, circle)
            period = 1 / 125 if cfg["robot"]["controller"].startswith("3") else 1 / 500
            policy = FollowPolicy(strategy_from_config(cfg["tracking"]), BandPassGate.from_config(cfg["tracking"]),
                                  period, circle.center_mm, circle.normal)  # fmt: skip
            runtime = HostRuntime(cfg, devices, session, registration=reg.robot_from_tracker, fixtures=fixtures,
                                  policy=policy, nasal_axis=circle.normal)  # fmt: skip
        duration = sc.follow_quick_s if quick else sc.follow_s
        print(f"[{name}] following for {duration:.0f} s ({sc.description})", flush=True)
        ctl.call("scenario", name=sc.hand)
        ctl.call("pedal", which="left", pressed=True)
        runtime.run(duration)
        ctl.call("pedal", which="left", pressed=False)
        if not runtime.loop.stats.cycles:
            raise RuntimeError("the control loop never ran")
        runtime.run(0.5)
        stats = runtime.loop.stats
        session.event("loop_stats", cycles=stats.cycles, deadline_misses=stats.deadline_misses)
        runtime.operator.close()
        runtime.loop.close()
    finally:
        if devices is not None:
            for f in (devices.tracker.stop, devices.robot.close, devices.link.close):
                with contextlib.suppress(Exception):
                    f()
        ctl.close()
        world.stop()
        session.close()
    time.sleep(0.1)
    from raess.scenarios.report import make_report

    out = report_dir or session.dir / "report"
    make_report(session.dir, out)
    return out
