"""The real-time loop (paper 1 Sections III-IV): one cycle per robot period (125 Hz CB3, 500 Hz e-Series).

Each cycle reads the robot's state (ur-rtde; its commands go to a process of their own,
:mod:`raess.devices.robot_commands`), drains the firmware bus (E2E-checked, fresh by the
firmware's clock), takes new tracker frames (the tracker client runs in its own process), sends the host
heartbeat at 50 Hz, decides the mode (:mod:`raess.control.modes`: stop > hold > the active motion source),
lets the active source propose a motion -- a procedure's :class:`raess.control.sources.MotionSource`, the
lens cleaning, or the following policy -- and commands servoL, or holds. The commanded speed never exceeds
what the fixtures allow (the minimum over hyperboloid, force and CT fixtures). This is the only place
outside :mod:`raess.devices` that commands the robot. Every decision and command is recorded, with the
cycle's number, to the session's ``commands.jsonl``; each cycle's compute time is measured against its
deadline.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from raess.bus import Link, Received
from raess.config import Config
from raess.control.cleaning import LensCleaning
from raess.control.modes import Decision, Mode, Situation, Status, decide
from raess.control.path_follow import PathFollower
from raess.control.sources import MotionSource
from raess.devices.robot import RobotState, describe_safety
from raess.fixtures import EndoscopeState, FixtureSet, SpeedLimit
from raess.geometry import matrix_to_rotvec, norm3, rotvec_to_matrix
from raess.heartbeat import Heartbeat
from raess.host_clock import host_uptime_ms
from raess.instrument_estimate import InstrumentEstimate
from raess.session import Session
from raess.tracking.orientation import angular_allowed, angular_velocity, constrain_angular, rotation_between

# what the heartbeat tells the firmware of each mode
HOST_STATE = {Mode.FOLLOW: "FOLLOWING", Mode.CLEANING: "CLEANING", Mode.MOVE: "READY", Mode.HOLD: "HOLD",
              Mode.STOPPED: "HOLD"}  # fmt: skip
TRACKER_FRAMES_KEPT = 400  # the frames procedures read (mean poses, the rim trace): several seconds at 60 Hz


class TargetPolicy(Protocol):
    """Where the endoscope tip should go, and how fast to approach it (paper 1 Sec. III, Fig. 4)."""

    def target(self, instrument_mm: np.ndarray, instrument_axis: np.ndarray, tip_mm: np.ndarray) -> np.ndarray | None:
        """The tip target (mm), or None to hover (dead zone)."""
        ...

    def velocity(self, error_mm: np.ndarray, allowed_mm_s: float) -> np.ndarray:
        """Approach velocity (mm/s) for a position error, never above ``allowed_mm_s``."""
        ...


@runtime_checkable
class FeedForwardPolicy(Protocol):
    """A policy that also takes the instrument's velocity (feed-forward, :mod:`raess.tracking.feed_forward`)
    and is told when following (re-)engages."""

    def set_instrument_velocity(self, velocity_mm_s: np.ndarray | None) -> None: ...
    def reset(self) -> None: ...


class RobotPort(Protocol):
    def read(self) -> RobotState: ...
    def age(self, now: float | None = None) -> float: ...
    def servo_l(self, pose: np.ndarray, dt: float, lookahead: float = 0.1, gain: float = 300.0) -> object: ...
    def hold(self) -> None: ...

    # optional: ``command_error`` (str | None), why the robot cannot be commanded (raess.devices.robot)


class TrackerPort(Protocol):
    def poll(self) -> list[Any]: ...
    def is_fresh(self, name: str, timeout_s: float, now: float | None = None) -> bool: ...


@dataclass
class Operator:
    """What the console asks for (never a substitute for the pedal)."""

    inhibit: bool = False
    clean_requested: bool = False


@dataclass
class CycleStats:
    cycles: int = 0
    deadline_misses: int = 0
    compute_s: list[float] = field(default_factory=list)


@dataclass
class ControlLoop:
    cfg: Config
    robot: RobotPort
    link: Link
    tracker: TrackerPort | None
    fixtures: FixtureSet
    policy: TargetPolicy | None  # following: None until bring-up has set it up
    registration: np.ndarray | None  # 4x4 tracker (camera, mm) -> robot base (mm); None before registration
    session: Session | None = None
    nasal_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))  # into the nose, robot frame
    clock: Callable[[], float] = time.monotonic
    operator: Operator = field(default_factory=Operator)
    estimate: InstrumentEstimate = field(default_factory=InstrumentEstimate)
    stats: CycleStats = field(default_factory=CycleStats)
    decision: Decision = field(default_factory=lambda: Decision(Status.STARTING))
    source: MotionSource | None = None  # a procedure's motion, installed by the runtime (raess.control.sources)
    frames: list[Any] = field(default_factory=list)  # the newest tracker frames, for procedures
    last_robot: RobotState | None = None
    cycle_no: int = 0
    limit: SpeedLimit | None = None
    limits: list[SpeedLimit] = field(default_factory=list)
    endoscope: EndoscopeState | None = None
    cleaning: LensCleaning | None = None
    _right_presses: int | None = None
    _instrument_rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    _holding: bool = False
    _hold_deferred: bool = False  # a hold not sent while the robot link is silent (see cycle)
    _commands_lost: bool = False  # the robot's commands failed; the firmware was asked to stop (see cycle)
    _next_stop_request: float = 0.0
    _engaged: MotionSource | None = None  # the source the loop last (re)engaged
    _tracker_error: str | None = None
    _tracker_frame: int | None = None  # the newest tracker frame in the estimate (for the frame -> servoL latency)
    _last_mode: Mode | None = None
    _ref_mm: np.ndarray | None = None  # the commanded reference the servo follows (integrated velocity)
    _ref_rot: np.ndarray | None = None  # the commanded orientation (integrated angular velocity), when commanded
    orientation_tau_s: float = 0.1  # the exponential law on the axis angle (raess.tracking.orientation)
    max_ref_lead_mm: float = 5.0  # the reference may lead the measured tip by this much, no more
    max_ref_lead_rad: float = 0.1  # ... and the commanded axis the measured one by this angle
    _commands: Any = None
    frame_hooks: list[Callable[[Received], None]] = field(default_factory=list)

    @property
    def mode(self) -> Mode:
        return self.decision.mode

    @property
    def reason(self) -> str:
        return self.decision.reason

    @property
    def status(self) -> Status:
        return self.decision.status

    def __post_init__(self) -> None:
        rate = 125.0 if self.cfg["robot"]["controller"].startswith("3") else 500.0
        self.period = 1.0 / rate
        if self.session is not None:
            self._commands = open(self.session.dir / "commands.jsonl", "a", buffering=1)  # noqa: SIM115
        self._beats = Heartbeat(self.link)
        self.estimate.gate_mm = float(self.cfg["tracking"]["dead_zone_high_mm"])  # outliers: the dead zone's eps_DH

    # ---- inputs ---------------------------------------------------------------------------------
    def _drain_bus(self) -> None:
        for r in self.link.drain(self.period / 2):  # a flood of frames must not take the cycle (Link.drain)
            if isinstance(r, Received):
                for hook in self.frame_hooks:
                    hook(r)
            if isinstance(r, Received) and r.usable and r.name == "ImuAccel" and self.estimate.ready:
                f = np.array([r.signals["Ax"], r.signals["Ay"], r.signals["Az"]])
                self.estimate.add_acceleration(self.clock(), f, self._instrument_rot)

    def _drain_tracker(self) -> None:
        if self.tracker is None:
            return
        frames = self.tracker.poll()
        error = getattr(self.tracker, "error", None)
        if error != self._tracker_error:  # the device vanished or failed, or is back: recorded once each
            self._tracker_error = error
            self._record({"event": "tracker_error", "error": error} if error else {"event": "tracker_reconnected"})
        if frames:
            self.frames += frames
            del self.frames[:-TRACKER_FRAMES_KEPT]
        if self.registration is None:
            return
        for frame in frames:
            pose = frame.poses.get("instrument")
            if pose is None:
                continue
            world = self.registration @ pose
            self._instrument_rot = world[:3, :3]
            self.estimate.add_position(frame.rx_time, world[:3, 3])
            self._tracker_frame = frame.frame

    def _robot_events(self) -> None:
        """The robot client's reconnections (raess.devices.robot), recorded as they happen."""
        events = getattr(self.robot, "events", None)
        while events:
            self._record(events.pop(0))

    def _heartbeat(self, now: float) -> None:
        self._beats.beat(now, HOST_STATE[self.mode])

    def situation(self, robot: RobotState, now: float) -> Situation:
        link = self.link
        st = link.latest("SafetyState")
        fw_fresh = link.is_fresh("SafetyState", now)
        fw_stop = bool(st and (st.signals["State"] == "STOP" or not st.signals["RunPermit"]))
        pedals = link.latest("Pedals")
        right = int(pedals.signals["RightPressCount"]) if pedals else None
        requested = False
        if right is not None:
            if self._right_presses is not None and right != self._right_presses:
                requested = True
            self._right_presses = right
        requested = requested or self.operator.clean_requested
        self.operator.clean_requested = False
        robot_timeout = self.cfg["robot"]["state_timeout_ms"] / 1000.0
        instrument_fresh = self.tracker is not None and self.tracker.is_fresh(
            "instrument", 3.0 / self.cfg["tracker"]["pose_rate_hz"], now
        )
        command_error = getattr(self.robot, "command_error", None)
        src = self.source
        return Situation(
            firmware_fresh=fw_fresh,
            firmware_stop=fw_stop,
            firmware_reason=str(st.signals["Reason"]) if st else "no data",
            robot_fresh=self.robot.age(now) <= robot_timeout,
            robot_stopped=robot.stopped,
            robot_reason=describe_safety(robot.safety_bits),
            pedals_fresh=link.is_fresh("Pedals", now),
            left_pedal_held=bool(pedals and pedals.signals["LeftPressed"]),
            cleaning_requested=requested,
            cleaning_active=self.cleaning is not None and not self.cleaning.done,
            console_inhibit=self.operator.inhibit,
            instrument_fresh=instrument_fresh,
            robot_commands_lost=command_error is not None,
            robot_commands_reason=command_error or "",
            force_fresh=link.is_fresh("Force", now),
            source_active=src is not None and not src.done,
            source_name=src.name if src is not None else "",
            following_ready=self.policy is not None
            and (self.registration is not None or isinstance(self.policy, PathFollower)),
            following_path=isinstance(self.policy, PathFollower),
        )

    # ---- the cycle -------------------------------------------------------------------------------
    def cycle(self) -> None:
        t_start = self.clock()
        self.cycle_no += 1
        robot = self.robot.read()
        self.last_robot = robot
        t_read = self.clock()
        self._robot_events()
        self._drain_bus()
        t_bus = self.clock()
        self._drain_tracker()
        now = self.clock()
        self._heartbeat(now)
        t_hb = self.clock()
        t_servo = 0.0
        sit = self.situation(robot, now)
        decision = decide(sit)
        mode, reason = decision.mode, decision.reason
        if mode is not Mode.CLEANING and self.cleaning is not None and not sit.cleaning_active:
            self.cleaning = None
        if decision != self.decision:
            self._record({"event": "mode", "mode": mode.value, "status": int(decision.status),
                          "status_name": decision.status.name, "reason": reason})  # fmt: skip
        self.decision = decision
        if mode is not Mode.MOVE:
            self._engaged = None
        if sit.robot_commands_lost:
            # the host can no longer move or hold the robot itself: the firmware drops the run permit, which
            # the controller's safeguard input turns into a stop; it stays latched until the operator clears
            # it. Asked again every 100 ms until the firmware reports the stop (a frame can be lost).
            if not self._commands_lost:
                self._commands_lost = True
                self._record({"event": "robot_commands_lost", "error": sit.robot_commands_reason})
            if not (sit.firmware_fresh and sit.firmware_stop) and now >= self._next_stop_request:
                self.link.send("StopRequest", Source="HOST_LOGIC", HostUptimeMs=host_uptime_ms(now))
                self._next_stop_request = now + 0.1
        elif self._commands_lost:
            self._commands_lost, self._next_stop_request = False, 0.0
            self._record({"event": "robot_commands_back"})
        tip = robot.tcp_mm
        axis = self._scope_axis(robot)
        moving = mode in (Mode.FOLLOW, Mode.CLEANING)
        if not moving or self._ref_mm is None or norm3(self._ref_mm - tip) > self.max_ref_lead_mm:
            self._ref_mm = tip.copy()  # (re)engage from where the robot is, never from a stale reference
            self._ref_rot = None
        ref = self._ref_mm
        state = EndoscopeState(tip, axis, robot.tcp_speed[:3] * 1000.0)
        desired_axis = self._desired_axis() if moving else None
        if desired_axis is None:
            self._ref_rot = None
        elif self._ref_rot is None or _angle(self._ref_rot[:, 2], axis) > self.max_ref_lead_rad:
            self._ref_rot = rotvec_to_matrix(robot.tcp_pose[3:])  # (re)engage from the robot's orientation
        ref_axis = axis if self._ref_rot is None else self._ref_rot[:, 2]
        # the servo follows the commanded reference with a lag (lookahead): the robot will be where the
        # reference is, so the fixtures judge both and the more restrictive wins (measured: judging the tip
        # alone let the robot run ~v * lookahead past k_2)
        ref_state = EndoscopeState(ref, ref_axis, state.velocity_mm_s)
        ev_tip, ev = self.fixtures.evaluate(state), self.fixtures.evaluate(ref_state)
        if ev_tip.limit.speed_mm_s < ev.limit.speed_mm_s:
            ev = ev_tip
        self.limit, self.limits, self.endoscope = ev.limit, ev.limits, state
        target = None
        instrument = self.estimate.position(now) if self.estimate.ready else None
        feed = self.policy if isinstance(self.policy, FeedForwardPolicy) else None
        if feed is not None:
            if mode is Mode.FOLLOW and self._last_mode is not Mode.FOLLOW:
                feed.reset()  # following (re-)engaged: a new hover point, no stale velocity
            feed.set_instrument_velocity(self.estimate.velocity(now) if instrument is not None else None)
        self._last_mode = mode
        v = np.zeros(3)  # hover unless the policy or the cleaning gives a motion (dead zone, first cycle)
        if mode is Mode.MOVE and self.source is not None:
            t_servo = self._move(robot, ev.limit.speed_mm_s, reason)
        elif mode is Mode.FOLLOW and self.policy is not None and (instrument is not None or sit.following_path):
            target = self.policy.target(tip if instrument is None else instrument, self._instrument_rot[:, 2], tip)
            if target is not None:
                v = self.policy.velocity(target - ref, ev.limit.speed_mm_s)
        elif mode is Mode.CLEANING:
            if self.cleaning is None:
                self.cleaning = LensCleaning(tip, -self.nasal_axis, **self._cleaning_args())
            v = self.cleaning.velocity(ref, self.period, ev.limit.speed_mm_s)
        if mode in (Mode.FOLLOW, Mode.CLEANING):
            v = self.fixtures.constrain(state, self.fixtures.constrain(ref_state, v))
            speed = norm3(v)
            if speed > ev.limit.speed_mm_s > 0:
                v = v * (ev.limit.speed_mm_s / speed)
            elif ev.limit.speed_mm_s <= 0:
                v = np.zeros(3)
            self._ref_mm = ref + v * self.period
            pose = robot.tcp_pose.copy()
            pose[:3] = self._ref_mm / 1000.0
            orient: dict[str, Any] = {}
            if self._ref_rot is not None and desired_axis is not None:
                w, w_allowed = self._angular(desired_axis, ref_axis, state, ref_state, ev.limit.speed_mm_s)
                self._ref_rot = rotvec_to_matrix(w * self.period) @ self._ref_rot
                pose[3:] = matrix_to_rotvec(self._ref_rot)
                orient = {"w_rad_s": w.round(5).tolist(), "allowed_rad_s": round(w_allowed, 6),
                          "axis": np.round(self._ref_rot[:, 2], 6).tolist()}  # fmt: skip
            t_servo = self.clock()
            self.robot.servo_l(
                pose, self.period, self.cfg["robot"]["servo_lookahead_s"], self.cfg["robot"]["servo_gain"]
            )
            t_servo = self.clock() - t_servo
            self._holding = self._hold_deferred = False
            self._record({"cmd": "servoL", "pose": pose.round(6).tolist(), "v_mm_s": v.round(3).tolist(),
                          "allowed": ev.limit.speed_mm_s, "by": ev.limit.source, "layer": ev.limit.layer,
                          "tip": tip.round(3).tolist(),
                          "frame": self._tracker_frame,
                          "target": None if target is None else np.round(target, 3).tolist(),
                          "instrument": None if instrument is None else np.round(instrument, 3).tolist(),
                          **orient})  # fmt: skip
        elif mode is Mode.MOVE:
            pass  # commanded above by the procedure's source (self._move)
        elif not self._holding and not sit.robot_fresh:
            # the robot link is silent: a servoStop would spin in ur-rtde until the controller answers, up
            # to its 3 s timeout, delaying every command after it, and then fail -- a "robot commands lost"
            # stop where a hold is due. Nothing is sent; the controller's servo keeps the last target, one
            # cycle's step ahead, so the robot comes to rest there. The hold goes out once the link is
            # back, if the loop still holds.
            if not self._hold_deferred:
                self._hold_deferred = True
                self._record({"cmd": "hold_deferred", "reason": reason})
        elif not self._holding:
            t_servo = self.clock()
            self.robot.hold()
            t_servo = self.clock() - t_servo
            self._holding, self._hold_deferred = True, False
            self._record({"cmd": "hold", "reason": reason})
        t_end = self.clock()
        compute = t_end - t_start
        self.stats.cycles += 1
        self.stats.compute_s.append(compute)
        if compute > self.period:
            self.stats.deadline_misses += 1
            # where the time went, so a stall can be traced to its part (robot read, bus, tracker, robot command)
            phases = {"robot_read": t_read - t_start, "bus": t_bus - t_read, "tracker": now - t_bus,
                      "heartbeat": t_hb - now, "robot_command": t_servo}  # fmt: skip
            phases["decide_and_record"] = compute - sum(phases.values())
            self._record({"event": "deadline_miss", "compute_s": compute,
                          "phases_ms": {k: round(v * 1000, 2) for k, v in phases.items()}})  # fmt: skip

    def _move(self, robot: RobotState, allowed_mm_s: float, reason: str) -> float:
        """One cycle of a procedure's motion source (raess.control.sources): its next pose at no more than
        the fixtures allow (at bring-up, the force layer), or a hold once it has arrived. Returns the time
        the robot command took."""
        src = self.source
        assert src is not None
        if self._engaged is not src:  # (re)engaged: from where the robot is (after a pause, a stop)
            src.engage(robot.tcp_pose)
            self._engaged = src
        pose = src.step(robot.tcp_pose, allowed_mm_s, self.period)
        t = self.clock()
        if pose is not None:
            self.robot.servo_l(
                pose, self.period, self.cfg["robot"]["servo_lookahead_s"], self.cfg["robot"]["servo_gain"]
            )
            self._holding = self._hold_deferred = False
            self._record({"cmd": "servoL", "pose": np.round(pose, 6).tolist(), "source": src.name,
                          "allowed": allowed_mm_s, "by": self.limit.source if self.limit else "",
                          "tip": robot.tcp_mm.round(3).tolist()})  # fmt: skip
        elif not self._holding:
            self.robot.hold()
            self._holding = True
            self._record({"cmd": "hold", "reason": f"{reason}: arrived"})
        return self.clock() - t

    def hold_for_shutdown(self) -> None:
        """The host is closing: the robot holds where it is (a last command of the loop's own)."""
        if not self._holding:
            self.robot.hold()
            self._holding = True
            self._record({"cmd": "hold", "reason": "host closing"})

    def bare_cycle(self, pose: np.ndarray) -> float:
        """A benchmark's baseline, in place of a cycle: read the robot, drain the bus, beat, servoL a fixed
        pose; returns its wall time (what any loop on these devices pays before it decides anything)."""
        ts = self.clock()
        self.robot.read()
        for _ in self.link.drain(self.period / 2):
            pass
        self._beats.beat(ts, "HOLD")
        self.robot.servo_l(pose, self.period, self.cfg["robot"]["servo_lookahead_s"], self.cfg["robot"]["servo_gain"])
        self._holding = False
        return self.clock() - ts

    def _desired_axis(self) -> np.ndarray | None:
        """The axis the policy wants (paper 1 Fig. 8), if it commands orientation at all."""
        get = getattr(self.policy, "target_axis", None)
        return None if get is None else get()

    def _angular(
        self, desired: np.ndarray, ref_axis: np.ndarray, state: EndoscopeState, ref_state: EndoscopeState,
        allowed_mm_s: float,
    ) -> tuple[np.ndarray, float]:  # fmt: skip
        """Angular velocity towards ``desired``: the exponential law, at most the allowed speed made angular
        (V / L), beyond k_2 only rotation that reduces the violated ratios (judged at the reference and the
        measured axis, as the tip).

        The allowed speed is also judged one lead further on (the reference axis turned on by its lead over
        the measured one): the servo's motion is a lagged average of the reference's, so the robot still
        turns at the speeds allowed a lead back while the reference already slows -- measured on the
        fixture-orientation run as an angular speed ~0.01 rad/s above the law early in the buffer layer."""
        lead = rotation_between(state.axis, ref_axis)
        if norm3(lead) > 1e-6:
            ahead_axis = rotvec_to_matrix(lead) @ ref_axis
            ahead = EndoscopeState(ref_state.tip_mm, ahead_axis, ref_state.velocity_mm_s)
            allowed_mm_s = min(allowed_mm_s, self.fixtures.evaluate(ahead).limit.speed_mm_s)
        allowed = angular_allowed(allowed_mm_s, float(self.cfg["endoscope"]["length_mm"]))
        w = angular_velocity(ref_axis, desired, self.period, allowed, self.orientation_tau_s)
        hyperboloid = next((f for f in self.fixtures.fixtures if getattr(f, "name", "") == "hyperboloid"), None)
        w = constrain_angular(hyperboloid, state, constrain_angular(hyperboloid, ref_state, w, allowed), allowed)
        return w, allowed

    def _scope_axis(self, robot: RobotState) -> np.ndarray:
        return rotvec_to_matrix(robot.tcp_pose[3:]) @ np.array([0.0, 0.0, 1.0])

    def _cleaning_args(self) -> dict[str, float]:
        c = self.cfg.get("cleaning", {})
        return {k: c[k] for k in ("retract_mm", "dwell_s", "speed_mm_s") if k in c}

    def _record(self, rec: dict[str, Any]) -> None:
        if self._commands is not None:
            self._commands.write(json.dumps({"t": self.clock(), "cycle": self.cycle_no, **rec}) + "\n")

    def close(self) -> None:
        if self._commands is not None:
            self._commands.close()


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arccos(np.clip(a @ b / (norm3(a) * norm3(b)), -1.0, 1.0)))
