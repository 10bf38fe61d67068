"""UR5 (CB3) kinematics: DH forward kinematics, analytic inverse kinematics, Jacobian, UR pose maths.

DH parameters (Universal Robots, "DH parameters for calculations of kinematics and dynamics", UR5):
``d = [0.089159, 0, 0, 0.10915, 0.09465, 0.0823]`` m, ``a = [0, -0.425, -0.39225, 0, 0, 0]`` m,
``alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]``; standard (distal) convention, link transform
``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.

Poses are UR poses ``[x, y, z, rx, ry, rz]``: position in metres in the base frame and a rotation vector
(axis * angle, radians), as URScript ``p[...]`` and RTDE ``actual_TCP_pose`` use them.

The inverse kinematics is the closed form of K. P. Hawkins, "Analytic Inverse Kinematics for the
Universal Robots UR-5/UR-10 Arms" (2013), written for the frames above: two shoulder branches (theta1),
two wrist branches (theta5), two elbow branches (theta3) = 8 solutions. At a wrist singularity
(sin theta5 = 0, joints 4 and 6 aligned) theta6 is free and is kept at the current joint value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from raess.geometry import matrix_to_rotvec, rotvec_to_matrix  # one home for the SO(3) maps (host and sim)

Vec = NDArray[np.float64]

D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
A = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])

#: UR5 datasheet: every joint +-360 deg.
Q_MIN = np.full(6, -2 * math.pi)
Q_MAX = np.full(6, 2 * math.pi)
#: UR5 (CB3) datasheet: "Speed: all joints 180 deg/s" -> pi rad/s for base, shoulder, elbow and wrists.
QD_MAX = np.full(6, math.pi)
#: Not in the datasheet; our choice, the upper end of the URScript joint accelerations (rad/s^2).
QDD_MAX = np.full(6, 15.0)

_SING_EPS = 1e-9


def _dh(theta: float, d: float, a: float, alpha: float) -> Vec:
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _inv(t: Vec) -> Vec:
    out = np.eye(4)
    r = t[:3, :3].T
    out[:3, :3] = r
    out[:3, 3] = -r @ t[:3, 3]
    return out


def pose_to_matrix(pose: Sequence[float]) -> Vec:
    """UR pose [x, y, z, rx, ry, rz] -> 4x4 homogeneous transform."""
    t = np.eye(4)
    t[:3, :3] = rotvec_to_matrix(pose[3:6])
    t[:3, 3] = np.asarray(pose[:3], dtype=float)
    return t


def matrix_to_pose(t: Vec) -> Vec:
    """4x4 homogeneous transform -> UR pose [x, y, z, rx, ry, rz]."""
    return np.concatenate([t[:3, 3], matrix_to_rotvec(t[:3, :3])])


def flange_frames(q: Sequence[float]) -> list[Vec]:
    """Base -> frame i transforms for i = 1..6 (frame 6 = tool flange)."""
    t = np.eye(4)
    out = []
    for i in range(6):
        t = t @ _dh(float(q[i]), D[i], A[i], ALPHA[i])
        out.append(t)
    return out


class UR5Kinematics:
    """Forward/inverse kinematics of the UR5 with a tool (TCP) offset relative to the flange.

    ``tcp_offset`` is a UR pose of the TCP in the flange frame (URScript ``set_tcp``), e.g. the endoscope tip.
    """

    def __init__(self, tcp_offset: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)) -> None:
        self.set_tcp(tcp_offset)

    def set_tcp(self, tcp_offset: Sequence[float]) -> None:
        self.tcp_offset = np.asarray(tcp_offset, dtype=float).copy()
        self._t_tcp = pose_to_matrix(self.tcp_offset)
        self._t_tcp_inv = _inv(self._t_tcp)

    # --- forward ---------------------------------------------------------------------------------------
    def fk_matrix(self, q: Sequence[float], *, with_tcp: bool = True) -> Vec:
        t = flange_frames(q)[-1]
        return t @ self._t_tcp if with_tcp else t

    def fk(self, q: Sequence[float], *, with_tcp: bool = True) -> Vec:
        """TCP (or flange) pose [x, y, z, rx, ry, rz] for joints q."""
        return matrix_to_pose(self.fk_matrix(q, with_tcp=with_tcp))

    def jacobian(self, q: Sequence[float], frames: list[Vec] | None = None) -> Vec:
        """Geometric 6x6 Jacobian of the TCP: [v; w] = J qd, both in the base frame."""
        if frames is None:
            frames = flange_frames(q)
        p_tcp = (frames[-1] @ self._t_tcp)[:3, 3]
        z = np.empty((6, 3))
        p = np.empty((6, 3))
        z[0], p[0] = (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
        for i in range(5):
            z[i + 1], p[i + 1] = frames[i][:3, 2], frames[i][:3, 3]
        r = p_tcp - p
        jac = np.empty((6, 6))
        jac[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
        jac[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
        jac[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
        jac[3:] = z.T
        return jac

    # --- inverse ---------------------------------------------------------------------------------------
    def ik_all(self, pose: Sequence[float], q6_hint: float = 0.0) -> list[Vec]:
        """All (up to 8) joint solutions in (-pi, pi] for a TCP pose; ``q6_hint`` is used at a wrist singularity."""
        t06 = pose_to_matrix(pose) @ self._t_tcp_inv
        return ik_flange(t06, q6_hint)

    def ik(self, pose: Sequence[float], q_near: Sequence[float]) -> Vec | None:
        """The solution nearest ``q_near`` (each joint shifted by 2*pi multiples within +-2*pi), or None."""
        q_near = np.asarray(q_near, dtype=float)
        sols = self.ik_all(pose, float(q_near[5]))
        best, best_cost = None, math.inf
        for s in sols:
            s = nearest_equivalent(s, q_near)
            cost = float(np.sum((s - q_near) ** 2))
            if cost < best_cost:
                best, best_cost = s, cost
        return best


def nearest_equivalent(q: Vec, q_ref: Vec) -> Vec:
    """Shift each joint by multiples of 2*pi towards ``q_ref``, staying inside +-2*pi."""
    out = q + 2 * math.pi * np.round((q_ref - q) / (2 * math.pi))
    out = np.where(out > Q_MAX, out - 2 * math.pi, out)
    return np.where(out < Q_MIN, out + 2 * math.pi, out)


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def ik_flange(t06: Vec, q6_hint: float = 0.0) -> list[Vec]:
    """Closed-form IK (Hawkins 2013) of the flange transform ``t06``: up to 8 solutions."""
    d1, d4, d5, d6 = D[0], D[3], D[4], D[5]
    a2, a3 = A[1], A[2]
    p05 = t06 @ np.array([0.0, 0.0, -d6, 1.0])
    r = math.hypot(p05[0], p05[1])
    if r < d4 - 1e-12:
        return []  # the wrist centre is inside the cylinder of radius d4 around the base axis
    psi = math.atan2(p05[1], p05[0])
    phi = math.acos(min(1.0, d4 / r))
    sols: list[Vec] = []
    for th1 in (psi + phi + math.pi / 2, psi - phi + math.pi / 2):
        s1, c1 = math.sin(th1), math.cos(th1)
        # cos/sin of theta5 from the flange axes (better conditioned than acos of the position form):
        # z6 . (s1, -c1, 0) = c5;  x6, y6 . (s1, -c1, 0) = s5 c6, -s5 s6
        c5 = t06[0, 2] * s1 - t06[1, 2] * c1
        xs = t06[0, 0] * s1 - t06[1, 0] * c1
        ys = t06[0, 1] * s1 - t06[1, 1] * c1
        s5_abs = math.hypot(xs, ys)
        for s5 in (s5_abs, -s5_abs):
            th5 = math.atan2(s5, c5)
            th6 = q6_hint if abs(s5) < _SING_EPS else math.atan2(-ys / s5, xs / s5)
            t01 = _dh(th1, d1, 0.0, ALPHA[0])
            t45 = _dh(th5, d5, 0.0, ALPHA[4])
            t56 = _dh(th6, d6, 0.0, ALPHA[5])
            t14 = _inv(t01) @ t06 @ _inv(t45 @ t56)
            # Frame 4's origin in frame 1: (a2 c2 + a3 c23, a2 s2 + a3 s23, d4).
            px, py = t14[0, 3], t14[1, 3]
            c3 = (px * px + py * py - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1.0 + 1e-9:
                continue
            c3 = max(-1.0, min(1.0, c3))
            for th3 in (math.acos(c3), -math.acos(c3)):
                th2 = math.atan2(py, px) - math.atan2(a3 * math.sin(th3), a2 + a3 * math.cos(th3))
                # R14 = Rz(th2 + th3 + th4) Rx(alpha4)  ->  Rz(th234) = R14 Rx(alpha4)^T
                r = t14[:3, :3] @ _dh(0.0, 0.0, 0.0, ALPHA[3])[:3, :3].T
                th234 = math.atan2(r[1, 0], r[0, 0])
                th4 = th234 - th2 - th3
                sols.append(np.array([_wrap(x) for x in (th1, th2, th3, th4, th5, th6)]))
    return sols
