"""CT-to-robot registration by paired fiducials (paper 1 eqs. 4-10, applied to CT <-> robot), and its check.

A lab registers the patient's CT the way paper 1 registers the tracker: fiducials whose CT coordinates are
known (skin markers or a head frame, located in the scan) are touched one after another with the tracked
pointer (the instrument); the tracker's averaged tip positions, mapped into the robot base frame through
the tracker registration (hand-eye, :mod:`raess.procedures.registration`), are paired with the CT points
and the SVD fit gives T_robot_ct. FRE is the residual over the fiducials; the expected TRE at the path
(Fitzpatrick, West & Maurer 1998) uses an FLE estimated from the FRE.

In simulation the world built its phantom from the same CT and publishes where it put it
(``world_from_ct``; the world frame is the robot base frame): :func:`registration_error` measures the
computed registration against that truth at the path's points — the error the executed path inherits.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raess.planning.transform import apply
from raess.procedures.service import ProcedureError, Service
from raess.registration.paired_point import RegistrationError, register_points


@dataclass(frozen=True)
class CTRegistration:
    T_robot_ct: np.ndarray
    fiducials_ct_mm: np.ndarray
    fiducials_robot_mm: np.ndarray
    fre_mm: float
    residuals_mm: list[float]
    fle_rms_mm: float

    def tre_mm(self, points_ct_mm: np.ndarray) -> np.ndarray:
        from raess.registration.paired_point import tre_from_fle

        robot = apply(self.T_robot_ct, points_ct_mm)
        return np.array([tre_from_fle(self.fiducials_robot_mm, self.fle_rms_mm, p) for p in robot])

    def save(self, path: Path) -> None:
        path.write_text(json.dumps({
            "T_robot_ct": self.T_robot_ct.tolist(), "fiducials_ct_mm": self.fiducials_ct_mm.tolist(),
            "fiducials_robot_mm": self.fiducials_robot_mm.tolist(), "fre_mm": self.fre_mm,
            "residuals_mm": self.residuals_mm, "fle_rms_mm": self.fle_rms_mm}, indent=1))  # fmt: skip


def register_ct(
    svc: Service,
    robot_from_tracker: np.ndarray,
    fiducials_ct_mm: np.ndarray,
    touch: Callable[[int, np.ndarray], None],
    *,
    tool: str = "instrument",
    settle_s: float = 0.9,
    dwell_s: float = 0.6,
) -> CTRegistration:
    """Touch each fiducial (``touch(i, p_ct)`` asks the surgeon, in simulation the world), average the
    pointer, fit. ProcedureError if a fiducial is not seen or the points do not register."""
    fid = np.asarray(fiducials_ct_mm, float)
    robot_pts = []
    for i, p in enumerate(fid):
        touch(i, p)  # it may block (a socket, a person): the loop keeps the heartbeat meanwhile
        svc.wait(settle_s)
        pose = svc.mean_pose(tool, dwell_s)
        robot_pts.append((robot_from_tracker @ pose)[:3, 3])
    robot = np.array(robot_pts)
    try:
        reg = register_points(fid, robot)
    except RegistrationError as exc:
        raise ProcedureError(f"CT registration failed: {exc}") from None
    return CTRegistration(reg.transform, fid, robot, float(reg.fre_mm), reg.residuals_mm.round(4).tolist(),
                          float(reg.fle_rms_mm))  # fmt: skip


def registration_error(T_est: np.ndarray, T_true: np.ndarray, points_ct_mm: np.ndarray) -> dict[str, float]:
    """The computed CT -> robot transform against the truth: at the given CT points (max / mean / RMS, mm),
    and as rotation (deg) and translation at the CT origin (mm)."""
    e = np.linalg.norm(apply(T_est, points_ct_mm) - apply(T_true, points_ct_mm), axis=1)
    dR = T_est[:3, :3] @ T_true[:3, :3].T
    angle = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))))
    return {"max_mm": float(e.max()), "mean_mm": float(e.mean()), "rms_mm": float(np.sqrt(np.mean(e**2))),
            "rotation_deg": angle, "translation_mm": float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))}  # fmt: skip
