"""Joint motion of the simulated UR5: servo tracking, speed control, linear/joint moves and stops.

Servo model (URScript ``servoj(q, a, v, t, lookahead_time, gain)``; servoL = servoj of the IK of the pose):
``a`` and ``v`` are ignored, as the URScript manual says for servoj. Our choice of a model with the
documented meaning of the two parameters: the commanded target is smoothed by a first-order filter with
time constant ``lookahead_time`` (0.03-0.2 s: "smoothens the trajectory with this lookahead time"), the
joints then follow that set-point (RTDE ``target_q``) with a proportional loop of time constant
``3 / gain`` s (gain 100-2000: "proportional gain for following target position"; gain 300 -> 10 ms).
Both filters are discretised exactly, so every gain is stable at 125 and 500 Hz. The joint velocity is then
limited in acceleration (``QDD_MAX``) and speed (``QD_MAX``) by one common scale factor, which keeps the
direction of motion (the path) while slowing it.

Speed control (``speedj`` / ``speedl``): the commanded velocity is approached with the command's
acceleration; speedL maps the tool velocity to joints with a damped least-squares Jacobian inverse.

Stops decelerate the joint velocity vector linearly to zero (direction kept) at a given joint
deceleration (protective, safeguard, emergency stop, ``stopj``) or tool deceleration (``stopl``).

Moves (``movel`` / ``movej``) follow a trapezoidal speed profile along the straight line in tool space
(position linear, orientation by the rotation vector of the relative rotation) or in joint space.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from raess_sim.ur5.kinematics import (
    QD_MAX,
    QDD_MAX,
    UR5Kinematics,
    Vec,
    matrix_to_pose,
    matrix_to_rotvec,
    rotvec_to_matrix,
)


class Mode(Enum):
    IDLE = "idle"
    SERVO = "servo"
    SPEEDJ = "speedj"
    SPEEDL = "speedl"
    MOVEJ = "movej"
    MOVEL = "movel"
    STOPPING = "stopping"


@dataclass
class _Profile:
    """Trapezoidal profile over a distance: s(t) in [0, length]."""

    length: float
    v: float
    a: float

    def __post_init__(self) -> None:
        self.v = max(1e-9, self.v)
        self.a = max(1e-9, self.a)
        t_acc = self.v / self.a
        if self.a * t_acc * t_acc >= self.length:  # triangular: never reaches v
            t_acc = math.sqrt(self.length / self.a)
            self.v = self.a * t_acc
        self.t_acc = t_acc
        self.t_flat = max(0.0, (self.length - self.a * t_acc * t_acc) / self.v)
        self.duration = 2 * t_acc + self.t_flat

    def s(self, t: float) -> float:
        if t <= 0:
            return 0.0
        if t >= self.duration:
            return self.length
        if t < self.t_acc:
            return 0.5 * self.a * t * t
        s_acc = 0.5 * self.a * self.t_acc * self.t_acc
        if t < self.t_acc + self.t_flat:
            return s_acc + self.v * (t - self.t_acc)
        td = self.duration - t
        return self.length - 0.5 * self.a * td * td


class JointMotion:
    """The ideal (noise-free) joint state and the active motion command."""

    def __init__(self, kin: UR5Kinematics, q0: Vec) -> None:
        self.kin = kin
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(6)
        self.qdd = np.zeros(6)
        self.q_sp = self.q.copy()  # RTDE target_q
        self.qd_sp = np.zeros(6)
        self.mode = Mode.IDLE
        self._target_q = self.q.copy()
        self._lookahead = 0.1
        self._gain = 300.0
        self._speed_target = np.zeros(6)
        self._speed_acc = 1.0
        self._xd = np.zeros(6)
        self._stop_v0 = np.zeros(6)
        self._stop_duration = 0.0
        self._stop_t = 0.0
        self._move_t = 0.0
        self._move_profile: _Profile | None = None
        self._move_from: Vec = self.q.copy()
        self._move_to: Vec = self.q.copy()
        self._move_rot: Vec = np.zeros(3)
        self._move_r0: Vec = np.eye(3)
        self.move_done = True

    # --- commands ----------------------------------------------------------------------------------------
    def servo(self, q_target: Vec, lookahead: float, gain: float) -> None:
        if self.mode is not Mode.SERVO:
            self.q_sp = self.q.copy()
            self.qd_sp = self.qd.copy()
        self.mode = Mode.SERVO
        self._target_q = np.asarray(q_target, dtype=float)
        self._lookahead = min(0.2, max(0.03, lookahead))
        self._gain = min(2000.0, max(100.0, gain))

    def speedj(self, qd: Vec, acc: float) -> None:
        self.mode = Mode.SPEEDJ
        self._speed_target = np.asarray(qd, dtype=float)
        self._speed_acc = max(1e-6, acc)

    def speedl(self, xd: Vec, acc: float) -> None:
        if self.mode is not Mode.SPEEDL:
            self._xd = self.kin.jacobian(self.q) @ self.qd
        self.mode = Mode.SPEEDL
        self._speed_target = np.asarray(xd, dtype=float)
        self._speed_acc = max(1e-6, acc)

    def stop_joint(self, dec: float | Vec) -> None:
        """Decelerate to rest at joint deceleration ``dec`` (rad/s^2, scalar or per joint)."""
        dec_v = np.broadcast_to(np.asarray(dec, dtype=float), (6,))
        t = float(np.max(np.abs(self.qd) / np.maximum(dec_v, 1e-9)))
        self._begin_stop(t)

    def stop_tool(self, dec: float) -> None:
        """Decelerate to rest at tool deceleration ``dec`` (m/s^2 on the TCP's linear speed)."""
        v = self.kin.jacobian(self.q) @ self.qd
        lin = float(np.linalg.norm(v[:3]))
        t = lin / max(dec, 1e-9) if lin > 1e-6 else float(np.max(np.abs(self.qd)) / max(dec, 1e-9))
        self._begin_stop(t)

    def _begin_stop(self, duration: float) -> None:
        self._stop_v0 = self.qd.copy()
        self._stop_duration = duration
        self._stop_t = 0.0
        self.mode = Mode.STOPPING
        self.move_done = True

    def movej(self, q_target: Vec, v: float, a: float) -> None:
        self._move_from = self.q.copy()
        self._move_to = np.asarray(q_target, dtype=float)
        dist = float(np.max(np.abs(self._move_to - self._move_from)))
        self._move_profile = _Profile(dist, min(v, float(QD_MAX[0])), a)
        self._move_t = 0.0
        self.mode = Mode.MOVEJ
        self.move_done = dist < 1e-12

    def movel(self, pose: Vec, v: float, a: float) -> None:
        t0 = self.kin.fk_matrix(self.q)
        self._move_from = t0[:3, 3].copy()
        self._move_r0 = t0[:3, :3].copy()
        self._move_to = np.asarray(pose[:3], dtype=float)
        self._move_rot = matrix_to_rotvec(rotvec_to_matrix(pose[3:6]) @ self._move_r0.T)
        lin = float(np.linalg.norm(self._move_to - self._move_from))
        ang = float(np.linalg.norm(self._move_rot))
        # the profile runs on the path length; a pure rotation runs on the angle
        length = lin if lin > 1e-9 else ang
        self._move_profile = _Profile(length, v, a)
        self._move_t = 0.0
        self.mode = Mode.MOVEL
        self.move_done = length < 1e-12

    def hold(self) -> None:
        """Forget the command; stay where we are (only valid at rest)."""
        self.mode = Mode.IDLE
        self.qd[:] = 0.0
        self.q_sp = self.q.copy()
        self.qd_sp[:] = 0.0

    @property
    def at_rest(self) -> bool:
        return self.mode is Mode.IDLE or (self.mode is Mode.STOPPING and self._stop_t >= self._stop_duration)

    # --- integration ---------------------------------------------------------------------------------------
    def step(self, dt: float) -> Vec | None:
        """Advance by dt. Returns the joint target that the motion wanted (for the limit check) or None."""
        qd_prev = self.qd.copy()
        wanted: Vec | None = None
        if self.mode is Mode.SERVO:
            k1 = 1.0 - math.exp(-dt / self._lookahead)
            q_sp_new = self.q_sp + k1 * (self._target_q - self.q_sp)
            self.qd_sp = (q_sp_new - self.q_sp) / dt
            self.q_sp = q_sp_new
            k2 = 1.0 - math.exp(-dt / (3.0 / self._gain))
            qd_des = k2 * (self.q_sp - self.q) / dt
            self._limited(qd_des, dt)
            wanted = self._target_q
        elif self.mode is Mode.SPEEDJ:
            step = self._speed_acc * dt
            self._limited(self.qd + np.clip(self._speed_target - self.qd, -step, step), dt)
        elif self.mode is Mode.SPEEDL:
            err = self._speed_target - self._xd
            lin_err = float(np.linalg.norm(err[:3]))
            step = self._speed_acc * dt
            if lin_err > step:
                err = err * (step / lin_err)
            self._xd = self._xd + err
            jac = self.kin.jacobian(self.q)
            lam = 1e-4
            qd_des = jac.T @ np.linalg.solve(jac @ jac.T + lam * np.eye(6), self._xd)
            self._limited(qd_des, dt, keep_acc=False)
        elif self.mode is Mode.STOPPING:
            self._stop_t += dt
            frac = 0.0 if self._stop_duration <= 0 else max(0.0, 1.0 - self._stop_t / self._stop_duration)
            self.qd = self._stop_v0 * frac
            self.q = self.q + self.qd * dt
            if frac == 0.0:
                self.mode = Mode.IDLE
        elif self.mode in (Mode.MOVEJ, Mode.MOVEL):
            wanted = self._move_step(dt)
        else:
            self.qd[:] = 0.0
        if self.mode is not Mode.SERVO:
            self.q_sp = self.q.copy()
            self.qd_sp = self.qd.copy()
        self.qdd = (self.qd - qd_prev) / dt
        return wanted

    def _limited(self, qd_des: Vec, dt: float, keep_acc: bool = True) -> None:
        delta = qd_des - self.qd
        amax = QDD_MAX * dt
        s_a = float(np.min(np.where(np.abs(delta) > amax, amax / np.maximum(np.abs(delta), 1e-300), 1.0)))
        qd = self.qd + s_a * delta if keep_acc else self.qd + np.clip(delta, -amax, amax)
        s_v = float(np.min(np.where(np.abs(qd) > QD_MAX, QD_MAX / np.maximum(np.abs(qd), 1e-300), 1.0)))
        self.qd = qd * s_v
        self.q = self.q + self.qd * dt

    def _move_step(self, dt: float) -> Vec | None:
        prof = self._move_profile
        assert prof is not None
        self._move_t += dt
        frac = 1.0 if prof.length < 1e-12 else prof.s(self._move_t) / prof.length
        if self.mode is Mode.MOVEJ:
            q_new = self._move_from + frac * (self._move_to - self._move_from)
        else:
            t = np.eye(4)
            t[:3, 3] = self._move_from + frac * (self._move_to - self._move_from)
            t[:3, :3] = rotvec_to_matrix(self._move_rot * frac) @ self._move_r0
            sol = self.kin.ik(matrix_to_pose(t), self.q)
            if sol is None:
                return None
            q_new = sol
        self.qd = (q_new - self.q) / dt
        self.q = q_new
        if self._move_t >= prof.duration:
            self.mode = Mode.IDLE
            self.qd[:] = 0.0
            self.move_done = True
        return q_new
