"""Endoscope-marker -> robot TCP calibration by hand-eye (OpenCV ``calibrateHandEye``), and its collection plan.

Paper 1 (Section III.A, eq. 11) needs the tracked endoscope marker tied to the robot: "there is a certain
error in the registration method that can be fixed by manually adjusting the TCP". We calibrate it instead.
The marker rides on the TCP and the camera is fixed (eye-to-hand). For pairs i of robot TCP pose
``G_i = T_base_tcp`` and tracked marker pose ``M_i = T_world_marker`` (world = NDI camera, or the reference
marker), ``G_i X inv(M_i) = Y`` is constant, with the unknowns ``X = T_tcp_marker`` and ``Y = T_base_world``.
That is OpenCV's eye-in-hand problem with ``target2cam := inv(M_i)``, whose "cam2gripper" output is ``X``.

The planner is pure: it says which TCP poses to visit (rotation diversity about several non-parallel axes is
what makes AX = XB well conditioned; Tsai & Lenz 1989), checks a collected set, and calibrates with residuals.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from raess.registration.transforms import check_transform, invert, make_transform, mean_transform, rotation_angle_deg

METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis")
MIN_POSES = 3  # two relative motions: the mathematical minimum


class HandEyeError(ValueError):
    """The collected poses cannot give a well-conditioned hand-eye calibration; the message says why."""


@dataclass(frozen=True)
class DiversityCriteria:
    """What a pose set needs. Defaults follow common practice for optical trackers (>= 10 poses,
    inter-pose rotations of tens of degrees about at least two clearly different axes)."""

    min_poses: int = 8
    min_max_rotation_deg: float = 15.0  # the largest relative rotation between two poses
    min_axis_spread: float = 0.3  # 2nd / 1st singular value of the relative rotation vectors (0: one axis)


@dataclass(frozen=True)
class DiversityReport:
    n_poses: int
    max_rotation_deg: float
    axis_spread: float
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def rotation_diversity(tcp_poses: Sequence[np.ndarray], criteria: DiversityCriteria | None = None) -> DiversityReport:
    """How well a set of TCP poses conditions the hand-eye problem, with the unmet criteria named."""
    c = criteria or DiversityCriteria()
    Gs = [check_transform(G, f"tcp pose {i}") for i, G in enumerate(tcp_poses)]
    n = len(Gs)
    rvecs = []
    for i in range(n):
        for j in range(i + 1, n):
            rvecs.append(Rotation.from_matrix(Gs[i][:3, :3].T @ Gs[j][:3, :3]).as_rotvec())
    if rvecs:
        V = np.array(rvecs)
        max_rot = float(np.degrees(np.max(np.linalg.norm(V, axis=1))))
        s = np.linalg.svd(V, compute_uv=False)
        spread = float(s[1] / s[0]) if s[0] > 1e-12 else 0.0
    else:
        max_rot, spread = 0.0, 0.0
    problems = []
    if n < max(c.min_poses, MIN_POSES):
        problems.append(f"only {n} poses; collect at least {max(c.min_poses, MIN_POSES)}")
    if max_rot < c.min_max_rotation_deg:
        problems.append(f"largest rotation between poses is {max_rot:.1f} deg; need >= {c.min_max_rotation_deg} deg")
    if spread < c.min_axis_spread:
        problems.append(
            f"rotation axes too alike (spread {spread:.2f} < {c.min_axis_spread}); rotate about another axis too"
        )
    return DiversityReport(n, max_rot, spread, problems)


def plan_hand_eye_poses(
    T_base_tcp_center: np.ndarray,
    n_poses: int = 12,
    tilt_deg: float = 20.0,
    twist_deg: float = 30.0,
    offset_mm: float = 30.0,
) -> list[np.ndarray]:
    """TCP poses to visit, around a centre pose at which the endoscope marker faces the camera.

    Pose k tilts the TCP by ``tilt_deg`` about an in-plane axis whose azimuth steps by the golden angle
    (so any prefix of the plan is spread out), twists it about the TCP z by alternately +/- ``twist_deg``
    scaled, and shifts it within ``offset_mm``. Pose 0 is the centre. Tilts stay moderate so the marker
    stays visible; the plan is checked against :class:`DiversityCriteria` before it is returned.
    """
    G0 = check_transform(T_base_tcp_center, "T_base_tcp_center")
    if n_poses < MIN_POSES:
        raise HandEyeError(f"n_poses must be at least {MIN_POSES}, got {n_poses}")
    if not (0 < tilt_deg <= 45 and 0 <= twist_deg <= 90 and offset_mm >= 0):
        raise HandEyeError("tilt_deg must be in (0, 45], twist_deg in [0, 90], offset_mm >= 0")
    golden = np.pi * (3.0 - np.sqrt(5.0))
    poses = [G0.copy()]
    for k in range(1, n_poses):
        az = k * golden
        tilt_axis = np.array([np.cos(az), np.sin(az), 0.0])
        twist = twist_deg * (1 if k % 2 else -1) * (0.5 + 0.5 * ((k // 2) % 2))
        R = Rotation.from_rotvec(np.radians(tilt_deg) * tilt_axis) * Rotation.from_euler("z", twist, degrees=True)
        shift = offset_mm * np.array([np.cos(az + np.pi / 2), np.sin(az + np.pi / 2), 0.5 * np.cos(2 * az)])
        poses.append(G0 @ make_transform(R.as_matrix(), shift))
    report = rotation_diversity(poses, DiversityCriteria(min_poses=min(n_poses, DiversityCriteria.min_poses)))
    if not report.ok:
        raise HandEyeError("planned poses are not diverse enough: " + "; ".join(report.problems))
    return poses


@dataclass(frozen=True)
class HandEyeResult:
    T_tcp_marker: np.ndarray  # X: the endoscope marker in the TCP frame
    T_base_world: np.ndarray  # Y: the tracker's world (NDI or reference marker) in the robot base
    residual_mm: np.ndarray  # per pair: marker position, robot chain G X vs tracker chain Y M
    residual_deg: np.ndarray  # per pair: marker orientation, same comparison
    diversity: DiversityReport
    method: str

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.residual_mm**2)))

    @property
    def rms_deg(self) -> float:
        return float(np.sqrt(np.mean(self.residual_deg**2)))


def calibrate_marker_to_tcp(
    pairs: Sequence[tuple[np.ndarray, np.ndarray]],
    method: str = "park",
    criteria: DiversityCriteria | None = None,
    require_diversity: bool = True,
) -> HandEyeResult:
    """Calibrate from collected (T_base_tcp, T_world_marker) pairs; residuals per pair.

    Refuses too few poses, and (unless ``require_diversity=False``) sets that fail the diversity criteria.
    """
    import cv2  # opencv-python-headless; imported here so the rest of raess works without it

    if method not in METHODS:
        raise HandEyeError(f"unknown hand-eye method {method!r}; one of {METHODS}")
    if len(pairs) < MIN_POSES:
        raise HandEyeError(f"need at least {MIN_POSES} (robot pose, marker pose) pairs, got {len(pairs)}")
    Gs = [check_transform(g, f"pairs[{i}] robot TCP pose") for i, (g, _) in enumerate(pairs)]
    Ms = [check_transform(m, f"pairs[{i}] marker pose") for i, (_, m) in enumerate(pairs)]
    report = rotation_diversity(Gs, criteria)
    if require_diversity and not report.ok:
        raise HandEyeError("collected poses are not diverse enough: " + "; ".join(report.problems))
    Minv = [invert(M) for M in Ms]
    flag = {
        "tsai": cv2.CALIB_HAND_EYE_TSAI,
        "park": cv2.CALIB_HAND_EYE_PARK,
        "horaud": cv2.CALIB_HAND_EYE_HORAUD,
        "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
        "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
    }[method]
    R, t = cv2.calibrateHandEye(
        [G[:3, :3] for G in Gs],
        [G[:3, 3] for G in Gs],
        [M[:3, :3] for M in Minv],
        [M[:3, 3] for M in Minv],
        method=flag,
    )
    if R is None or not np.all(np.isfinite(R)) or not np.all(np.isfinite(t)):
        raise HandEyeError(f"OpenCV calibrateHandEye ({method}) returned no solution")
    X = make_transform(R, np.asarray(t).reshape(3))
    Y = mean_transform([G @ X @ Mi for G, Mi in zip(Gs, Minv, strict=True)])
    pred = [G @ X for G in Gs]  # marker in base, via the robot
    meas = [Y @ M for M in Ms]  # marker in base, via the tracker
    res_mm = np.array([np.linalg.norm(p[:3, 3] - q[:3, 3]) for p, q in zip(pred, meas, strict=True)])
    res_deg = np.array([rotation_angle_deg(p[:3, :3].T @ q[:3, :3]) for p, q in zip(pred, meas, strict=True)])
    return HandEyeResult(X, Y, res_mm, res_deg, report, method)
