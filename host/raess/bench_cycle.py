"""The control loop's cycle compute on its own: no world, no scheduler, no other process.

``raess bench loop`` measures the cycle on the whole simulated OR, where two cores are shared with the
world, the firmware and the tracker client: its numbers mix the cycle's own cost with preemption and cache
contention. This bench runs the same :class:`raess.control.loop.ControlLoop` -- the configured fixtures on
a nostril circle, the follow policy, the fused instrument estimate, the E2E-checked bus, a recorded session
-- against a robot that is where it was commanded, a 20 Hz tracker and a firmware on a virtual CAN bus
(the traffic of the simulated OR's bus log), on a simulated clock at 500 Hz. The named baselines, measured
in the same run: a bare cycle (robot read, bus drain, heartbeat, servoL of a fixed pose: what
``raess bench loop`` calls the bare cycle) and the 2 ms period.

Benchmarks measure and print; they assert nothing.
"""

from __future__ import annotations

import math
import tempfile
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raess.bus import Link, open_bus
from raess.config import Config, load_config
from raess.devices.robot import NORMAL, RobotState
from raess.devices.tracker import TrackerFrame

RATE_HZ = 500.0
CENTRE_MM = np.array([-487.8, -109.7, 201.4])  # the nostril the simulated OR's registration finds
NORMAL_IN = np.array([-0.0742, -0.0482, -0.9961])


class SimClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@dataclass
class ExactRobot:
    """A robot that is where it was last commanded (the cycle's cost, not the servo's lag)."""

    clock: SimClock
    tcp: np.ndarray
    servos: int = 0

    def read(self) -> RobotState:
        return RobotState(self.tcp.copy(), np.zeros(6), np.zeros(6), NORMAL, self.clock.t, self.clock.t)

    def age(self, now: float | None = None) -> float:
        return 0.0

    def servo_l(self, pose, dt, lookahead=0.1, gain=300.0) -> bool:
        self.tcp = np.array(pose, float)
        self.servos += 1
        return True

    def hold(self) -> None:
        pass


@dataclass
class HandTracker:
    """The instrument tip on a slow circle inside the nose, one frame every 50 ms (paper 1: 20 Hz)."""

    clock: SimClock
    centre_mm: np.ndarray
    frame: int = 0
    _next: float = 0.0
    _last: float = field(default=-1.0)

    def poll(self) -> list[TrackerFrame]:
        if self.clock.t < self._next:
            return []
        self._next = self.clock.t + 0.05
        self._last = self.clock.t
        self.frame += 3
        a = 2 * math.pi * 0.3 * self.clock.t
        pose = np.eye(4)
        pose[:3, 3] = self.centre_mm + 4.0 * np.array([math.cos(a), math.sin(a), 0.3 * math.sin(2 * a)])
        return [TrackerFrame(self.frame, self.clock.t, {"instrument": pose}, {})]

    def is_fresh(self, name: str, timeout_s: float, now: float | None = None) -> bool:
        return (self.clock.t if now is None else now) - self._last <= timeout_s


def _perpendicular(n: np.ndarray) -> np.ndarray:
    u = np.cross(n, [1.0, 0.0, 0.0])
    return u / np.linalg.norm(u)


def _nostril():
    from raess.procedures.nostril import fit_nostril

    u = _perpendicular(NORMAL_IN)
    w = np.cross(NORMAL_IN, u)
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    pts = CENTRE_MM + 5.4 * (np.outer(np.cos(angles), u) + np.outer(np.sin(angles), w))
    return fit_nostril(pts, NORMAL_IN)


def _scope_pose(tip_mm: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """A TCP pose at ``tip_mm`` whose z axis is ``axis`` (rotation vector of the shortest turn from z)."""
    from raess.tracking.orientation import rotation_between

    return np.concatenate([tip_mm / 1000.0, rotation_between(np.array([0.0, 0.0, 1.0]), axis)])


@dataclass
class Rig:
    loop: object
    fw: Link
    host: Link
    clock: SimClock
    robot: ExactRobot
    tracker: HandTracker
    session: object

    def close(self) -> None:
        self.loop.close()
        self.fw.close()
        self.host.close()
        self.session.close()


def rig(session_root: Path, cfg: Config | None = None) -> Rig:
    """The loop with a recorded session in ``session_root`` (bus log, commands), as the host runs it."""
    from raess.control.loop import ControlLoop
    from raess.fixtures.factory import build_fixtures
    from raess.session import Session
    from raess.tracking.policy import FollowPolicy

    cfg = cfg or load_config()
    clock = SimClock()
    chan = f"bench-cycle-{uuid.uuid4().hex}"
    fw = Link(open_bus(f"virtual:{chan}"), cfg, node="FW", clock=clock)
    session = Session.create(session_root, name="bench-cycle")
    host = Link(open_bus(f"virtual:{chan}"), cfg, clock=clock, session=session)
    circle = _nostril()
    fixtures = build_fixtures(cfg, circle)
    from raess.fixtures.factory import get_fixture

    force = get_fixture(fixtures, "force")
    policy = FollowPolicy.from_config(cfg, 1.0 / RATE_HZ, circle.center_mm, circle.normal,
                                      fixture=fixtures.fixtures[0].geometry)  # fmt: skip
    # where ``raess bench loop``'s run spends its time (its loop record): the tip 31 mm before the nostril,
    # 5.6 mm off the axis, looking along it -- the axis-line constraint in its buffer and danger layers
    off = _perpendicular(circle.normal)
    robot = ExactRobot(clock, _scope_pose(circle.center_mm - 31.0 * circle.normal + 5.6 * off, circle.normal))
    tracker = HandTracker(clock, circle.center_mm - 41.0 * circle.normal + 4.8 * off)
    loop = ControlLoop(cfg, robot, host, tracker, fixtures, policy, np.eye(4), session=session, clock=clock,
                       nasal_axis=circle.normal)  # fmt: skip
    # the firmware's force zone reaches the force layer as in raess.control.runtime
    loop.frame_hooks.append(
        lambda rx: force.update(str(rx.signals["Zone"])) if rx.name == "Force" and rx.usable else None
    )
    return Rig(loop, fw, host, clock, robot, tracker, session)


def _firmware(r: Rig, k: int) -> None:
    """The firmware's traffic as the simulated OR's bus log shows it (~430 frames/s): SafetyState, Force,
    ImuAccel and ImuGyro every 10 ms (every 5th cycle at 500 Hz), Pedals and FwStatus every 100 ms."""
    up = int(r.clock.t * 1000) % 2**32
    if k % 5 == 0:
        r.fw.send("SafetyState", State="NORMAL", Reason="NONE", RunPermit=1, Latched=0, UptimeMs=up)
        r.fw.send("Force", Zone=0, Fx=0.1, Fy=-0.1, Fz=0.2, Magnitude=0.26)
        r.fw.send("ImuAccel", Ax=0.01, Ay=-0.02, Az=9.81)
        r.fw.send("ImuGyro", Gx=0.001, Gy=0.002, Gz=-0.001)
    if k % 50 == 0:
        r.fw.send("Pedals", LeftPressed=1)
        r.fw.send("FwStatus", FwState=1, UptimeMs=up)


def cycle_times(cycles: int, bare: bool = False, layers: Counter | None = None) -> np.ndarray:
    """Wall time of each of ``cycles`` cycles at 500 Hz simulated time (``bare``: the baseline cycle);
    ``layers`` counts the binding limit's source and layer per cycle."""
    tmp = tempfile.TemporaryDirectory(prefix="raess-bench-cycle-")
    r = rig(Path(tmp.name))
    out = np.empty(cycles)
    pose = r.robot.tcp.copy()
    try:
        for k in range(cycles):
            r.clock.t += 1.0 / RATE_HZ
            _firmware(r, k)
            t0 = time.perf_counter()
            if bare:
                r.loop.bare_cycle(pose)
            else:
                r.loop.cycle()
            out[k] = time.perf_counter() - t0
            if layers is not None and r.loop.limit is not None:
                layers[f"{r.loop.limit.source} {r.loop.limit.layer}"] += 1
        if not bare and r.robot.servos < cycles // 2:
            raise RuntimeError(f"bench cycle: the loop followed in only {r.robot.servos} of {cycles} cycles "
                               f"(mode {r.loop.mode.value}: {r.loop.reason})")  # fmt: skip
    finally:
        r.close()
        tmp.cleanup()
    return out


def bench_cycle() -> list[str]:
    """The cycle's own compute per cycle at 500 Hz, against the bare cycle and the 2 ms period."""
    import os

    cycles = 5000 if os.environ.get("RAESS_BENCH_QUICK") == "1" else 30000
    bare = cycle_times(cycles, bare=True)
    layers: Counter = Counter()
    full = cycle_times(cycles, layers=layers)
    b50, b99 = np.percentile(bare, [50, 99])
    f50, f99 = np.percentile(full, [50, 99])
    period = 1.0 / RATE_HZ
    return [
        f"cycle compute (simulated clock, 500 Hz, following, {cycles} cycles): p50 {f50 * 1e3:.3f} ms, "
        f"p99 {f99 * 1e3:.3f} ms; bare cycle p50 {b50 * 1e3:.3f} ms, p99 {b99 * 1e3:.3f} ms",
        f"cycle compute: ratio p50 / bare p50 {f50 / b50:.1f}; ratio p99 / period {period * 1e3:.0f} ms: "
        f"{f99 / period:.2f}",
        "cycle compute: binding limit "
        + ", ".join(f"{name} {100 * n / cycles:.0f} %" for name, n in layers.most_common()),
    ]


if __name__ == "__main__":
    print("\n".join(bench_cycle()))
