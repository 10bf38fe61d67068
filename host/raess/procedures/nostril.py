"""Nostril key points and the circle fit (paper 1 eq. 1): the surgeon traces the rim with the instrument tip.

The tracked instrument tip, mapped into the robot frame by the registration, is recorded while the surgeon
goes once around the nostril; the circle fit gives the hyperboloid's base circle O, R_0 and normal.
"""

from __future__ import annotations

import time

import numpy as np

from raess.procedures.service import ProcedureError, Service
from raess.registration.circle_fit import CircleFit, fit_circle


def collect_rim(svc: Service, robot_from_tracker: np.ndarray, seconds: float, tool: str = "instrument") -> np.ndarray:
    """The tool's tracked positions (robot frame, mm) over ``seconds``, as the loop took them."""
    seen: dict[int, np.ndarray] = {}
    end = time.monotonic() + seconds
    svc.frames.clear()
    while time.monotonic() < end:
        svc.wait(0.1)
        for f in list(svc.frames):  # the loop keeps the newest few hundred frames: read them often
            pose = f.poses.get(tool)
            if pose is not None:
                seen[f.frame] = (robot_from_tracker @ pose)[:3, 3]
    pts = list(seen.values())
    if len(pts) < 12:
        raise ProcedureError(f"only {len(pts)} rim points were tracked in {seconds} s")
    return np.array(pts)


def fit_nostril(points_mm: np.ndarray, into_nose: np.ndarray, min_radius_mm: float = 2.0) -> CircleFit:
    fit = fit_circle(points_mm, into_nose)
    if fit.radius_mm < min_radius_mm:
        raise ProcedureError(f"nostril circle radius {fit.radius_mm:.2f} mm is implausible; trace the rim again")
    return fit
