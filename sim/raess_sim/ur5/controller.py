"""The simulated UR controller: robot/safety/program state, RTDE registers and the servo tick.

No sockets here; the servers (RTDE, dashboard, script port) call into this object under its lock, and
:meth:`URController.tick` advances it by one servo period (8 ms on CB3, 2 ms on e-Series: the controller
cycle that also sets the RTDE data rate, 125 / 500 Hz).

Stops, as the UR safety system does them (UR5 / e-Series user manuals, "Safety"):

* **Protective stop** (safety_status_bits bit 2, safety mode PROTECTIVE_STOP): raised on a joint position
  limit violation, by URScript ``protective_stop()`` or by the world. The program stops (runtime STOPPED);
  it is cleared only by the dashboard's ``unlock protective stop``, and not before
  ``protective_unlock_delay_s`` (the real controller refuses for 5 s). The control script then has to be
  uploaded again (ur-rtde ``reuploadScript()``), as on the real robot.
* **Safeguard stop** (bit 4, SAFEGUARD_STOP): while the run permit is low or stale. Motion decelerates, the
  program keeps running (ur-rtde commands still return True) but commands have no effect; after the
  permit is back the robot moves again only on a command sent after that moment.
* **Emergency stop** (bits 6 and 7, ROBOT_EMERGENCY_STOP): stop category 1: decelerate, then power off.
  Cleared by :meth:`release_emergency_stop` (the button), then dashboard ``power on`` and ``brake release``.

No stop clears by itself. Decelerations are our choices (the manuals give stopping times/distances per
configuration, not a number): see :class:`StopDecelerations`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from raess_sim.ur5 import states as st
from raess_sim.ur5.kinematics import Q_MAX, Q_MIN, UR5Kinematics, Vec, flange_frames, matrix_to_pose
from raess_sim.ur5.motion import JointMotion, Mode

#: A comfortable start pose away from singularities (shoulder/elbow bent, wrist pointing down).
HOME_Q = (0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)

#: ur-rtde control script command numbers (``process_cmd`` in the URScript embedded in ur_rtde 1.6.5).
CMD_MOVEJ, CMD_MOVEJ_IK, CMD_MOVEL, CMD_MOVEL_FK = 1, 2, 3, 4
CMD_SPEEDJ, CMD_SPEEDL, CMD_SERVOJ = 9, 10, 11
CMD_SPEED_STOP, CMD_SERVO_STOP = 15, 16
CMD_GET_INVERSE_KIN, CMD_PROTECTIVE_STOP, CMD_SET_TCP = 30, 31, 29
CMD_STOPL, CMD_STOPJ, CMD_GET_TCP_OFFSET, CMD_GET_FORWARD_KIN = 33, 34, 40, 44
CMD_SERVOL = 24
CMD_STOP_SCRIPT = 255
#: the script's real-time commands: processed every cycle, signal ready (1), never done (2).
REALTIME_CMDS = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})
READY, DONE = 1, 2


@dataclass(frozen=True)
class StopDecelerations:
    """Joint decelerations (rad/s^2) of the stops: from pi rad/s these stop in 0.16 / 0.26 / 0.39 s."""

    emergency: float = 20.0
    protective: float = 12.0
    safeguard: float = 8.0
    program: float = 12.0  # program stopped (stop script, dashboard stop, runtime error)


@dataclass
class Event:
    t: float
    kind: str
    detail: str = ""


@dataclass
class _Registers:
    in_int: list[int] = field(default_factory=lambda: [0] * 48)
    in_double: list[float] = field(default_factory=lambda: [0.0] * 48)
    in_bits: int = 0  # input bit registers 0..127
    out_int: list[int] = field(default_factory=lambda: [0] * 48)
    out_double: list[float] = field(default_factory=lambda: [0.0] * 48)
    out_bits: int = 0
    other_inputs: dict[str, Any] = field(default_factory=dict)


class URController:
    """State of one simulated UR5 controller; thread-safe through :attr:`lock`."""

    def __init__(
        self,
        version: tuple[int, int, int, int] = (3, 15, 7, 106331),
        *,
        q0: Sequence[float] = HOME_Q,
        tcp_offset: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        noise_std_rad: float = 2.5e-5,
        seed: int | None = None,
        permit_timeout_s: float | None = None,
        protective_unlock_delay_s: float = 5.0,
        decelerations: StopDecelerations | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> None:
        self.version = version
        self.eseries = version[0] >= 5
        self.dt = 0.002 if self.eseries else 0.008
        self.lock = threading.RLock()
        self.kin = UR5Kinematics(tcp_offset)
        self.motion = JointMotion(self.kin, np.asarray(q0, dtype=float))
        self.noise_std = noise_std_rad
        self._rng = np.random.default_rng(seed)
        self.dec = decelerations or StopDecelerations()
        self.protective_unlock_delay_s = protective_unlock_delay_s
        self.permit_timeout_s = permit_timeout_s
        self._on_event = on_event
        self.t = 0.0
        self.ticks = 0
        self.regs = _Registers()
        self.robot_mode = st.RobotMode.RUNNING
        self.program_running = False
        self.protective = False
        self._protective_since = 0.0
        self.safeguard = False
        self.estop = False
        self._permit = True
        self._permit_at = time.monotonic()
        self.input_seq = 0
        self._resume_after_seq = -1  # commands at or before this input sequence number are ignored
        self._reg_off = 0
        self._executing = False
        self._blocking: str | None = None
        self.events: list[Event] = []
        self.exec_time = 0.0
        self.payload = 0.0
        self.actual_q = self.motion.q.copy()
        self._ik_cache: Vec | None = None
        self._ik_cache_seq = -1

    # --- events ---------------------------------------------------------------------------------------------
    def _event(self, kind: str, detail: str = "") -> None:
        ev = Event(self.t, kind, detail)
        self.events.append(ev)
        if self._on_event is not None:
            self._on_event(ev)

    # --- inputs from servers / world --------------------------------------------------------------------
    def write_inputs(self, values: dict[str, object]) -> None:
        """Apply one RTDE input data package (name -> value)."""
        with self.lock:
            r = self.regs
            for name, v in values.items():
                if name.startswith("input_int_register_"):
                    r.in_int[int(name[19:])] = int(v)  # type: ignore[call-overload]
                elif name.startswith("input_double_register_"):
                    r.in_double[int(name[22:])] = float(v)  # type: ignore[arg-type]
                elif name.startswith("input_bit_register_"):
                    bit = 1 << int(name[19:])
                    r.in_bits = (r.in_bits | bit) if v else (r.in_bits & ~bit)
                elif name == "input_bit_registers0_to_31":
                    r.in_bits = (r.in_bits & ~0xFFFFFFFF) | (int(v) & 0xFFFFFFFF)  # type: ignore[call-overload]
                elif name == "input_bit_registers32_to_63":
                    r.in_bits = (r.in_bits & ~(0xFFFFFFFF << 32)) | ((int(v) & 0xFFFFFFFF) << 32)  # type: ignore[call-overload]
                else:
                    r.other_inputs[name] = v
            self.input_seq += 1

    def set_safeguard_permit(self, permit: bool) -> None:
        """The run permit (the firmware's stop line on the safeguard input). Low -> safeguard stop."""
        with self.lock:
            self._permit = bool(permit)
            self._permit_at = time.monotonic()

    def trigger_emergency_stop(self) -> None:
        with self.lock:
            if not self.estop:
                self.estop = True
                self._event("emergency_stop")
                self.motion.stop_joint(self.dec.emergency)
                self._stop_program("emergency stop", decelerate=False)

    def release_emergency_stop(self) -> None:
        """The e-stop button is released; the robot stays powered off until dashboard power on/brake release."""
        with self.lock:
            if self.estop:
                self.estop = False
                self._event("emergency_stop_released")

    def trigger_protective_stop(self, reason: str = "external") -> None:
        with self.lock:
            self._protective_stop(reason)

    def _protective_stop(self, reason: str) -> None:
        if self.protective or self.estop:
            return
        self.protective = True
        self._protective_since = self.t
        self._event("protective_stop", reason)
        self.motion.stop_joint(self.dec.protective)
        self._stop_program("protective stop", decelerate=False)

    def unlock_protective_stop(self) -> str:
        """Dashboard ``unlock protective stop``; returns the controller's reply line."""
        with self.lock:
            if self.protective and self.t - self._protective_since < self.protective_unlock_delay_s:
                return (
                    "Cannot unlock protective stop until 5s after occurrence. "
                    "Always inspect cause of protective stop before unlocking"
                )
            if self.protective:
                self.protective = False
                self._event("protective_stop_unlocked")
            return "Protective stop releasing"

    def power_on(self) -> str:
        with self.lock:
            if self.estop:
                return "Powering on"  # the controller accepts; nothing happens while the e-stop is pressed
            if self.robot_mode == st.RobotMode.POWER_OFF:
                self.robot_mode = st.RobotMode.IDLE
                self._event("power_on")
            return "Powering on"

    def power_off(self) -> str:
        with self.lock:
            self._stop_program("power off")
            self.motion.hold()
            self.robot_mode = st.RobotMode.POWER_OFF
            self._event("power_off")
            return "Powering off"

    def brake_release(self) -> str:
        with self.lock:
            if not self.estop and self.robot_mode in (st.RobotMode.IDLE, st.RobotMode.POWER_ON):
                self.robot_mode = st.RobotMode.RUNNING
                self._event("brake_release")
            return "Brake releasing"

    # --- program (the uploaded ur-rtde control script) ----------------------------------------------------
    def start_program(self, reg_offset: int = 0) -> bool:
        """A script arrived on the script port: run it as the ur-rtde control script if the robot can."""
        with self.lock:
            if self.protective or self.estop or self.robot_mode != st.RobotMode.RUNNING:
                self._event("program_refused", "robot not ready")
                return False
            self._reg_off = reg_offset
            self.program_running = True
            self._executing = False
            self._blocking = None
            self.regs.out_int[reg_offset] = READY  # signal_ready()
            # registers keep the last command of the previous program: act only on what arrives from now on
            self._resume_after_seq = self.input_seq
            self._event("program_started")
            return True

    def stop_program(self, reason: str) -> None:
        with self.lock:
            self._stop_program(reason)

    def _stop_program(self, reason: str, *, decelerate: bool = True) -> None:
        if not self.program_running:
            return
        self.program_running = False
        self._blocking = None
        self._event("program_stopped", reason)
        if decelerate and self.motion.mode is not Mode.STOPPING and not self.motion.at_rest:
            self.motion.stop_joint(self.dec.program)
        elif self.motion.mode is not Mode.STOPPING:
            self.motion.hold()

    # --- the servo tick --------------------------------------------------------------------------------------
    def _check_permit(self) -> None:
        stale = self.permit_timeout_s is not None and time.monotonic() - self._permit_at > self.permit_timeout_s
        ok = self._permit and not stale
        if not ok and not self.safeguard:
            self.safeguard = True
            self._event("safeguard_stop", "permit stale" if self._permit else "permit low")
            if not self.estop and not self.protective:
                self.motion.stop_joint(self.dec.safeguard)
        elif ok and self.safeguard:
            self.safeguard = False
            self._resume_after_seq = self.input_seq
            self._event("safeguard_released")

    def _motion_allowed(self) -> bool:
        return (
            self.program_running
            and not self.safeguard
            and not self.protective
            and not self.estop
            and self.robot_mode == st.RobotMode.RUNNING
            and self.input_seq > self._resume_after_seq
        )

    def tick(self) -> None:
        """Advance one servo period."""
        t0 = time.perf_counter()
        with self.lock:
            self._check_permit()
            if self.program_running:
                self._script_step()
            wanted = self.motion.step(self.dt)
            if self.program_running and self.motion.mode in (Mode.MOVEL,) and wanted is None:
                self._runtime_error("get_inverse_kin(): no solution")
            self._check_limits(wanted)
            if self.estop and self.motion.at_rest and self.robot_mode != st.RobotMode.POWER_OFF:
                self.robot_mode = st.RobotMode.POWER_OFF
                self.motion.hold()
                self._event("powered_off_by_emergency_stop")
            if self._blocking is not None and self.program_running:
                self._finish_blocking()
            self.t += self.dt
            self.ticks += 1
            noise = self._rng.normal(0.0, self.noise_std, 6) if self.noise_std > 0 else 0.0
            self.actual_q = self.motion.q + noise
        self.exec_time = time.perf_counter() - t0

    def _check_limits(self, wanted: Vec | None) -> None:
        q = self.motion.q
        if wanted is not None and (np.any(wanted > Q_MAX) or np.any(wanted < Q_MIN)):
            j = int(np.argmax(np.maximum(wanted - Q_MAX, Q_MIN - wanted)))
            self._protective_stop(f"joint {j} position limit: target {wanted[j]:.4f} rad")
        if np.any(q > Q_MAX) or np.any(q < Q_MIN):
            j = int(np.argmax(np.maximum(q - Q_MAX, Q_MIN - q)))
            self.motion.q = np.clip(q, Q_MIN, Q_MAX)
            self.motion.hold()
            self._protective_stop(f"joint {j} position limit reached")

    def _runtime_error(self, msg: str) -> None:
        self._event("runtime_error", msg)
        self._stop_program(msg)

    # --- the ur-rtde control script, as a state machine over the RTDE registers -------------------------
    def _in_d(self, i: int) -> float:
        return self.regs.in_double[self._reg_off + i]

    def _vec(self, start: int, n: int = 6) -> Vec:
        return np.array([self._in_d(start + k) for k in range(n)])

    def _set_out_int(self, i: int, v: int) -> None:
        self.regs.out_int[self._reg_off + i] = v

    def _set_out_doubles(self, values: Sequence[float]) -> None:
        for k, v in enumerate(values):
            self.regs.out_double[self._reg_off + k] = float(v)

    def _script_step(self) -> None:
        cmd = self.regs.in_int[self._reg_off]
        if cmd in REALTIME_CMDS:
            self._realtime(cmd)
            self._set_out_int(0, READY)
        elif cmd == 0:
            if self._blocking is None:
                self._executing = False
                self._set_out_int(0, READY)
        elif not self._executing and self._blocking is None:
            self._executing = True
            if self._process(cmd) and self._blocking is None:
                self._set_out_int(0, DONE)

    def _realtime(self, cmd: int) -> None:
        if not self._motion_allowed():
            return
        m = self.motion
        if cmd == CMD_SERVOL:
            # The script solves the IK every cycle; the answer only changes when the registers do.
            if self._ik_cache_seq != self.input_seq or self._ik_cache is None:
                self._ik_cache = self.kin.ik(self._vec(0), m.q)
                self._ik_cache_seq = self.input_seq
            q = self._ik_cache
            if q is None:
                self._runtime_error("get_inverse_kin(): no solution")
                return
            m.servo(q, self._in_d(9), self._in_d(10))
        elif cmd == CMD_SERVOJ:
            m.servo(self._vec(0), self._in_d(9), self._in_d(10))
        elif cmd == CMD_SPEEDL:
            m.speedl(self._vec(0), self._in_d(6))
        elif cmd == CMD_SPEEDJ:
            m.speedj(self._vec(0), self._in_d(6))

    def _process(self, cmd: int) -> bool:
        """One non-real-time command. Returns False if the script ended (255)."""
        m = self.motion
        async_ = self.regs.in_int[self._reg_off + 1] == 1
        if cmd == CMD_STOP_SCRIPT:
            self._stop_program("stop script (255)")
            return False
        if cmd in (CMD_MOVEJ, CMD_MOVEJ_IK, CMD_MOVEL, CMD_MOVEL_FK):
            if not self._motion_allowed():
                return True
            target = self._vec(0)
            v, a = self._in_d(6), self._in_d(7)
            if cmd == CMD_MOVEJ_IK:
                q = self.kin.ik(target, m.q)
                if q is None:
                    self._runtime_error("get_inverse_kin(): no solution")
                    return True
                target = q
            if cmd == CMD_MOVEL_FK:
                target = self.kin.fk(target)
            if cmd in (CMD_MOVEJ, CMD_MOVEJ_IK):
                if np.any(target > Q_MAX) or np.any(target < Q_MIN):
                    self._protective_stop("movej target outside joint limits")
                    return True
                m.movej(target, v, a)
            else:
                m.movel(target, v, a)
            if not async_:
                self._blocking = "move"
        elif cmd in (CMD_STOPL, CMD_STOPJ, CMD_SPEED_STOP, CMD_SERVO_STOP):
            dec = self._in_d(0)
            if m.mode is not Mode.IDLE and m.mode is not Mode.STOPPING:
                if cmd == CMD_STOPJ:
                    m.stop_joint(dec)
                else:
                    m.stop_tool(dec)
            if cmd in (CMD_STOPL, CMD_STOPJ) and not async_:
                self._blocking = "stop"
        elif cmd == CMD_SET_TCP:
            self.kin.set_tcp(self._vec(0))
            self._event("set_tcp", ",".join(f"{x:.6g}" for x in self.kin.tcp_offset))
        elif cmd == CMD_GET_TCP_OFFSET:
            self._set_out_doubles(self.kin.tcp_offset)
        elif cmd == CMD_GET_FORWARD_KIN:
            q = self._vec(0)
            self._set_out_doubles(self.kin.fk(q))
        elif cmd == CMD_GET_INVERSE_KIN:
            q = self.kin.ik(self._vec(0), self._vec(6))
            if q is None:
                self._runtime_error("get_inverse_kin(): no solution")
                return True
            self._set_out_doubles(q)
        elif cmd == CMD_PROTECTIVE_STOP:
            self._protective_stop("protective_stop() from script")
        return True

    def _finish_blocking(self) -> None:
        m = self.motion
        if (self._blocking == "move" and m.move_done) or (self._blocking == "stop" and m.at_rest):
            self._blocking = None
            self._set_out_int(0, DONE)

    # --- outputs -------------------------------------------------------------------------------------------
    @property
    def safety_mode(self) -> st.SafetyMode:
        if self.estop:
            return st.SafetyMode.ROBOT_EMERGENCY_STOP
        if self.protective:
            return st.SafetyMode.PROTECTIVE_STOP
        if self.safeguard:
            return st.SafetyMode.SAFEGUARD_STOP
        return st.SafetyMode.NORMAL

    @property
    def safety_status_bits(self) -> int:
        bits = 0
        if self.estop:
            bits |= st.SAFETY_EMERGENCY_STOPPED | st.SAFETY_ROBOT_EMERGENCY_STOPPED
        if self.protective:
            bits |= st.SAFETY_PROTECTIVE_STOPPED
        if self.safeguard:
            bits |= st.SAFETY_SAFEGUARD_STOPPED
        if bits:
            bits |= st.SAFETY_STOPPED_DUE_TO_SAFETY
        else:
            bits = st.SAFETY_NORMAL
        return bits

    @property
    def robot_status_bits(self) -> int:
        bits = 0
        if self.robot_mode not in (st.RobotMode.POWER_OFF, st.RobotMode.DISCONNECTED):
            bits |= st.ROBOT_POWER_ON
        if self.program_running:
            bits |= st.ROBOT_PROGRAM_RUNNING
        return bits

    @property
    def runtime_state(self) -> st.RuntimeState:
        return st.RuntimeState.PLAYING if self.program_running else st.RuntimeState.STOPPED

    def tcp_pose(self) -> Vec:
        """Actual TCP pose [x, y, z, rx, ry, rz] (what actual_TCP_pose reports).

        The world asks at 1 kHz, the joints move at the servo rate: the forward kinematics is cached per
        joint state (it was a third of the world loop's time)."""
        with self.lock:
            key = np.asarray(self.actual_q, float).tobytes()
            if key != getattr(self, "_tcp_key", None):
                self._tcp_pose = self.kin.fk(self.actual_q)
                self._tcp_key = key
            return np.array(self._tcp_pose, copy=True)

    def snapshot(self) -> dict[str, Any]:
        """All output values of this cycle, by RTDE name (registers as lists under short keys)."""
        with self.lock:
            m = self.motion
            q = self.actual_q
            frames = flange_frames(q)
            t_tcp = frames[-1] @ self.kin._t_tcp
            jac = self.kin.jacobian(q, frames)
            powered = self.robot_mode not in (st.RobotMode.POWER_OFF, st.RobotMode.DISCONNECTED)
            running = self.robot_mode == st.RobotMode.RUNNING
            jm = st.JOINT_RUNNING if running else (st.JOINT_IDLE if powered else st.JOINT_POWER_OFF)
            stopped = self.safeguard or self.protective or self.estop
            current = tuple(0.3 + 0.05 * math.sin(x) for x in q) if powered else (0.0,) * 6
            r = self.regs
            return {
                "timestamp": self.t,
                "target_q": tuple(m.q_sp),
                "target_qd": tuple(m.qd_sp),
                "target_qdd": tuple(m.qdd),
                "target_current": current,
                "target_moment": (0.0,) * 6,
                "actual_q": tuple(q),
                "actual_qd": tuple(m.qd),
                "actual_current": current,
                "actual_current_window": (0.0,) * 6,
                "actual_current_as_torque": (0.0,) * 6,
                "joint_control_output": (0.0,) * 6,
                "actual_TCP_pose": tuple(matrix_to_pose(t_tcp)),
                "actual_TCP_speed": tuple(jac @ m.qd),
                "actual_TCP_force": (0.0,) * 6,
                "target_TCP_pose": tuple(self.kin.fk(m.q_sp)),
                "target_TCP_speed": tuple(jac @ m.qd_sp),
                "joint_temperatures": (31.5, 32.0, 31.0, 34.0, 34.5, 35.0),
                "actual_joint_voltage": (47.8,) * 6 if powered else (0.0,) * 6,
                "actual_digital_input_bits": 0,
                "actual_digital_output_bits": 0,
                "actual_execution_time": self.exec_time * 1000.0,
                "robot_mode": int(self.robot_mode),
                "joint_mode": (jm,) * 6,
                "safety_mode": int(self.safety_mode),
                "safety_status": int(self.safety_mode),
                "actual_tool_accelerometer": (0.0, 0.0, 9.81),
                "speed_scaling": 0.0 if stopped else 1.0,
                "target_speed_fraction": float(r.other_inputs.get("speed_slider_fraction", 1.0)),
                "actual_momentum": 0.0,
                "actual_main_voltage": 48.0,
                "actual_robot_voltage": 48.0 if powered else 0.0,
                "actual_robot_current": 1.2 if powered else 0.0,
                "runtime_state": int(self.runtime_state),
                "elbow_position": tuple(frames[1][:3, 3]),  # origin of DH frame 2 = the elbow joint
                "elbow_velocity": (0.0, 0.0, 0.0),
                "robot_status_bits": self.robot_status_bits,
                "safety_status_bits": self.safety_status_bits,
                "analog_io_types": 0,
                "standard_analog_input0": 0.0,
                "standard_analog_input1": 0.0,
                "standard_analog_output0": 0.004,
                "standard_analog_output1": 0.004,
                "io_current": 0.05,
                "euromap67_input_bits": 0,
                "euromap67_output_bits": 0,
                "euromap67_24V_voltage": 0.0,
                "euromap67_24V_current": 0.0,
                "tool_mode": 0,
                "tool_analog_input_types": 0,
                "tool_analog_input0": 0.0,
                "tool_analog_input1": 0.0,
                "tool_output_voltage": 0,
                "tool_output_current": 0.0,
                "tool_temperature": 33.0,
                "tcp_force_scalar": 0.0,
                "output_bit_registers0_to_31": r.out_bits & 0xFFFFFFFF,
                "output_bit_registers32_to_63": (r.out_bits >> 32) & 0xFFFFFFFF,
                "input_bit_registers0_to_31": r.in_bits & 0xFFFFFFFF,
                "input_bit_registers32_to_63": (r.in_bits >> 32) & 0xFFFFFFFF,
                "tool_output_mode": 0,
                "tool_digital_output0_mode": 0,
                "tool_digital_output1_mode": 0,
                "payload": self.payload,
                "payload_cog": (0.0, 0.0, 0.0),
                "payload_inertia": (0.0,) * 6,
                "script_control_line": 0,
                "ft_raw_wrench": (0.0,) * 6,
                "joint_position_deviation_ratio": 0.0,
                "collision_detection_ratio": 0.0,
                "time_scale_source": 0,
                "out_int": list(r.out_int),
                "out_double": list(r.out_double),
                "in_int": list(r.in_int),
                "in_double": list(r.in_double),
                "out_bits": r.out_bits,
                "in_bits": r.in_bits,
            }
