"""The simulated world's own record, read back for the mode and fault tests and the reaction benchmark (mode
logic judged on the simulated robot's own record), and the stop allowances they grant, each built from the
configuration.

What is read: ``robot/ur5_truth.csv`` (one row per controller cycle: controller time, joint positions and
velocities, safety bits), ``robot/ur5_events.jsonl`` (safeguard stop / release), ``world.csv`` (the world's
time next to the controller's, 200 Hz) and ``world_events.jsonl`` (what the simulated surgeon did, the
permit). Never what a host believes.

TCP speed: J(q) qd with the UR5's own kinematics and the endoscope TCP. ``qd`` in the record is noise-free
while the recorded TCP pose carries the joint-encoder noise (2.5e-5 rad, ~10 mm/s when differentiated at
500 Hz), so the speed is not taken from pose differences.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from raess_sim.ur5.controller import StopDecelerations
from raess_sim.ur5.kinematics import UR5Kinematics

from raess.config import Config

SAFEGUARD_BIT = 1 << 4  # RTDE safety_status_bits: safeguard stopped
HOLD_DECELERATION_M_S2 = 2.0  # raess.devices.robot.RobotClient.hold(): servoStop(2.0)
AT_REST_MM_S = 0.5  # "at rest": TCP speed below this
SLOW_TOLERANCE = 1.05  # "at V_S": at most 5 % above it (servo ripple)


def read_events(path: Path) -> list[dict[str, Any]]:
    """JSON lines; a torn last line (the writer is still running) is skipped."""
    out = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def _rows(path: Path, columns: list[str]) -> np.ndarray:
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                out.append([float(row[c]) for c in columns])
            except (TypeError, ValueError, KeyError):
                continue  # the row being written
    return np.array(out, float).reshape(-1, len(columns))


@dataclass
class Allowances:
    """How long after a surgeon's action (or a stop) the robot may still move, from ``config/raess.toml``.

    Each is the sum of the documented delays on its path, plus one ``firmware.host_timeout_ms`` as the
    scheduling margin of a loaded machine (a host late by more than that is stopped by the firmware anyway).
    With the shipped configuration (CB3, 125 Hz): pedal 192 ms (bounce 3 + debounce 20 + tick 1 + cycle 8 +
    robot state 50 + servoStop ramp from V_0 at 2 m/s^2 10 + margin 100); tracker 368 ms (stale after 3
    frames 150 + the frame in flight 50 + cycle 8 + robot state 50 + ramp 10 + margin 100); slow zone 729 ms
    (Force timeout 50 + cycle 8 + (lookahead 0.1 s + 3 / gain) * ln((V_0 - V_S) / (0.05 V_S)) 571 + margin
    100); permit
    50 ms (SafetyState timeout; an operator stop through the host gets the margin on top).
    """

    pedal_s: float  # left pedal released -> at rest
    tracker_s: float  # instrument marker hidden (or the tracker's cable pulled) -> at rest
    rtde_s: float  # the robot's RTDE connection lost -> at rest (the servo settles on its last target)
    slow_s: float  # force enters eps_L..eps_H -> speed <= V_S
    permit_s: float  # force >= eps_H -> permit low (world record)
    margin_s: float  # the scheduling margin (one firmware.host_timeout_ms)
    cycle_s: float  # one controller cycle
    v_slow_mm_s: float
    eps_low_n: float
    eps_high_n: float

    @classmethod
    def from_config(cls, cfg: Config) -> Allowances:
        rate = 125.0 if cfg["robot"]["controller"].startswith("3") else 500.0
        cycle = 1.0 / rate
        robot_state = cfg["robot"]["state_timeout_ms"] / 1000.0
        margin = cfg["firmware"]["host_timeout_ms"] / 1000.0
        tick = 1.0 / cfg["firmware"]["tick_hz"]
        v0 = cfg["fixture"]["v0_mm_s"]
        ramp = v0 / 1000.0 / HOLD_DECELERATION_M_S2  # servoStop from V_0
        prof = cfg.profile(cfg.default_profile_index)
        pedal = (
            cfg["sim"]["world"]["pedal_bounce_ms"] / 1000.0  # the switch settles
            + cfg["firmware"]["pedal_debounce_ms"] / 1000.0  # debounced; Pedals is sent on the change
            + tick
            + cycle  # the host's next cycle decides HOLD
            + robot_state  # servoStop reaches the controller (the host's own bound on robot state)
            + ramp
            + margin
        )
        pose_period = 1.0 / cfg["tracker"]["pose_rate_hz"]
        tracker = 3 * pose_period + pose_period + cycle + robot_state + ramp + margin  # loop: stale after 3 frames
        # the servo (lookahead filter, then the gain's loop) lets the speed above V_S decay exponentially: from
        # V_0 - V_S to the tolerance (SLOW_TOLERANCE - 1) V_S takes ln of their ratio time constants
        tau = cfg["robot"]["servo_lookahead_s"] + 3.0 / cfg["robot"]["servo_gain"]
        v_s = prof["v_slow_mm_s"]
        settle = tau * math.log((v0 - v_s) / ((SLOW_TOLERANCE - 1.0) * v_s))
        slow = cfg["bus"]["timeouts_ms"]["Force"] / 1000.0 + cycle + settle + margin
        permit = cfg["bus"]["timeouts_ms"]["SafetyState"] / 1000.0
        # RTDE lost: nothing reaches the controller; its servo settles on the last target from V_0 to at rest
        rtde = robot_state + cycle + tau * math.log(v0 / AT_REST_MM_S) + margin
        return cls(
            pedal, tracker, rtde, slow, permit, margin, cycle, prof["v_slow_mm_s"], prof["eps_low_n"],
            prof["eps_high_n"],
        )  # fmt: skip


class WorldRecord:
    """The record of one world run directory, read at the moment of construction."""

    def __init__(self, run_dir: Path, tcp_length_mm: float) -> None:
        self.run_dir = run_dir
        self.kin = UR5Kinematics((0.0, 0.0, tcp_length_mm / 1000.0, 0.0, 0.0, 0.0))
        cols = ["t", *(f"q{i}" for i in range(6)), *(f"qd{i}" for i in range(6)), "safety_status_bits"]
        truth = _rows(run_dir / "robot" / "ur5_truth.csv", cols)
        self.robot_t = truth[:, 0]
        self.q, self.qd = truth[:, 1:7], truth[:, 7:13]
        self.safety_bits = truth[:, 13].astype(int)
        clock = _rows(run_dir / "world.csv", ["t", "robot_t"])
        self._world_t, self._world_robot_t = clock[:, 0], clock[:, 1]
        self.world_events = read_events(run_dir / "world_events.jsonl")
        self.robot_events = read_events(run_dir / "robot" / "ur5_events.jsonl")

    def world_time(self, mono: float) -> float:
        """World time at the machine's monotonic time ``mono`` (world events carry both clocks; the world's
        clock slips when its loop falls far behind, so the nearest event before ``mono`` anchors it)."""
        anchors = [(float(e["mono"]), float(e["t"])) for e in self.world_events if "mono" in e]
        if not anchors:
            raise ValueError("this world record has no monotonic anchors (a world older than its 'mono' events)")
        before = [a for a in anchors if a[0] <= mono] or anchors[:1]
        m, t = before[-1]
        return t + (mono - m)

    def robot_time(self, world_t: float) -> float:
        """The controller's clock at world time ``world_t`` (the world records both, 200 Hz)."""
        return float(np.interp(world_t, self._world_t, self._world_robot_t))

    def speed_mm_s(self, mask: np.ndarray) -> np.ndarray:
        """TCP (endoscope tip) speed of the controller cycles in ``mask``, mm/s."""
        pairs = zip(self.q[mask], self.qd[mask], strict=True)
        return np.array([np.linalg.norm((self.kin.jacobian(q) @ qd)[:3]) * 1000.0 for q, qd in pairs])

    def window(self, world_t0: float, world_t1: float) -> np.ndarray:
        """Row mask of the controller cycles between two world times."""
        a, b = self.robot_time(world_t0), self.robot_time(world_t1)
        return (self.robot_t >= a) & (self.robot_t <= b)

    def max_speed(self, world_t0: float, world_t1: float) -> float:
        m = self.window(world_t0, world_t1)
        assert m.any(), f"no robot record between world t {world_t0:.3f} and {world_t1:.3f}"
        return float(self.speed_mm_s(m).max())

    def safeguard_stop_time(self) -> float:
        """Deceleration time of a safeguard stop from the fastest joint speed in the record (sim constant)."""
        return float(np.abs(self.qd).max()) / StopDecelerations().safeguard

    def events(self, kind: str, after: float = -math.inf) -> list[dict[str, Any]]:
        return [e for e in self.world_events if e.get("kind") == kind and e["t"] >= after]

    def robot_event_times(self, kind: str) -> list[float]:
        return [float(e["t"]) for e in self.robot_events if e.get("event") == kind]


def rest_after(rec: WorldRecord, world_t0: float, world_t1: float, at_rest_mm_s: float = AT_REST_MM_S) -> float:
    """Seconds from world time ``world_t0`` until the TCP is at rest for good (below ``at_rest_mm_s`` up to
    ``world_t1``), on the controller's clock; ``inf`` if it never settles in the window."""
    return rest_after_robot_t(rec, rec.robot_time(world_t0), rec.robot_time(world_t1), at_rest_mm_s)


def rest_after_robot_t(rec: WorldRecord, robot_t0: float, robot_t1: float, at_rest_mm_s: float = AT_REST_MM_S) -> float:
    """:func:`rest_after` from a time on the controller's own clock (a stop the controller recorded)."""
    m = (rec.robot_t >= robot_t0) & (rec.robot_t <= robot_t1)
    if not m.any():
        return math.inf
    v = rec.speed_mm_s(m)
    t = rec.robot_t[m]
    moving = np.nonzero(v >= at_rest_mm_s)[0]
    if not len(moving):
        return 0.0
    if moving[-1] == len(v) - 1:
        return math.inf
    return float(t[moving[-1] + 1] - robot_t0)


def permit_drop_after(rec: WorldRecord, world_t0: float) -> float:
    """Seconds from ``world_t0`` to the first run-permit drop the world saw after it; ``inf`` if none."""
    off = [e for e in rec.events("permit", after=world_t0) if e["value"] is False]
    return float(off[0]["t"] - world_t0) if off else math.inf
