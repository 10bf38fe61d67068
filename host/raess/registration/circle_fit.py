"""Nostril circle fit (paper 1 eq. 1): the base circle of the hyperboloid fixture.

Eq. 1, as we read it (docs/paper-notes.md), has three parts; we apply them in this order:

1. plane: ``min_F sum (F . (O - X_i))^2, ||F|| = 1`` -- the normal F is the right singular vector of the
   centred points with the smallest singular value (total least squares);
2. algebraic start: ``X = (A^T P A)^-1 A^T P L`` -- the linear (Kasa) circle fit in the plane,
   ``x^2 + y^2 = 2 a x + 2 b y + c`` with P = I;
3. geometric refinement: ``min_{O,R} sum (||O - X_i|| - R)^2`` in the plane (scipy ``least_squares``).

The normal is then oriented into the nose (the caller says which way that is), and the residuals the paper
reports (Section V.B) are returned: distance to the plane and in-plane distance from the centre minus R.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from raess.registration.transforms import as_points


class CircleFitError(ValueError):
    """The points cannot define a circle; the message says why."""


@dataclass(frozen=True)
class CircleFit:
    center_mm: np.ndarray  # O, (3,)
    radius_mm: float  # R_0
    normal: np.ndarray  # unit, pointing into the nose
    plane_residuals_mm: np.ndarray  # (N,) signed distance of each point from the plane (along normal)
    circle_residuals_mm: np.ndarray  # (N,) in-plane distance from the centre minus R

    @property
    def plane_rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.plane_residuals_mm**2)))

    @property
    def circle_rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.circle_residuals_mm**2)))

    @property
    def rms_mm(self) -> float:
        """RMS 3-D distance of the points from the fitted circle."""
        return float(np.sqrt(np.mean(self.plane_residuals_mm**2 + self.circle_residuals_mm**2)))


def _algebraic_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Kasa fit, the linear least squares of eq. 1's second line: [2x 2y 1] [a b c]^T = x^2 + y^2."""
    A = np.column_stack([2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))])
    L = np.sum(xy**2, axis=1)
    (a, b, c), *_ = np.linalg.lstsq(A, L, rcond=None)
    r2 = c + a * a + b * b
    return np.array([a, b]), float(np.sqrt(max(r2, 0.0)))


def fit_circle(
    points_mm: np.ndarray, into_nose: np.ndarray, *, collinear_tol: float = 0.01, min_angle_deg: float = 30.0
) -> CircleFit:
    """Fit the nostril circle to recorded key points (paper 1 eq. 1).

    ``into_nose``: any direction pointing into the nose (e.g. the mean endoscope axis while the points were
    recorded); the fitted normal is flipped to agree with it. It must make an angle of at least
    ``min_angle_deg`` with the fitted plane, otherwise which side is "in" is ambiguous.
    """
    try:
        X = as_points(points_mm, "circle points")
    except ValueError as exc:
        raise CircleFitError(str(exc)) from None
    if len(X) < 3:
        raise CircleFitError(f"need at least 3 points to fit a circle, got {len(X)}")
    hint = np.asarray(into_nose, float).reshape(-1)
    if hint.shape != (3,) or not np.all(np.isfinite(hint)) or np.linalg.norm(hint) < 1e-9:
        raise CircleFitError(f"into_nose must be a finite non-zero 3-vector, got {hint.tolist()}")
    c0 = X.mean(axis=0)
    _, s, Vt = np.linalg.svd(X - c0)
    if s[0] < 1e-9:
        raise CircleFitError("circle points all coincide")
    if s[1] < collinear_tol * s[0]:
        raise CircleFitError(
            f"circle points are (nearly) collinear (second/first principal extent {s[1] / s[0]:.2g}); "
            "record points all around the nostril"
        )
    e1, e2, normal = Vt[0], Vt[1], Vt[2]  # eq. 1, third line: F = smallest singular vector
    xy = np.column_stack([(X - c0) @ e1, (X - c0) @ e2])
    centre2, r_alg = _algebraic_circle(xy)  # eq. 1, second line

    def resid(p: np.ndarray) -> np.ndarray:  # eq. 1, first line
        return np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1]) - p[2]

    sol = least_squares(resid, np.array([centre2[0], centre2[1], r_alg]), method="lm", xtol=1e-12, ftol=1e-12)
    cx, cy, radius = sol.x
    if not (np.isfinite(radius) and radius > 0):
        raise CircleFitError(f"circle fit diverged (radius {radius})")
    radius = float(abs(radius))
    cos_hint = float(normal @ hint) / float(np.linalg.norm(hint))
    if abs(cos_hint) < np.sin(np.radians(min_angle_deg)):
        raise CircleFitError(
            f"into_nose makes {np.degrees(np.arcsin(abs(cos_hint))):.1f} deg with the fitted plane "
            f"(< {min_angle_deg} deg): cannot tell which side of the nostril is inside"
        )
    if cos_hint < 0:
        normal = -normal
    centre = c0 + cx * e1 + cy * e2
    plane_res = (X - centre) @ normal
    in_plane = (X - centre) - np.outer(plane_res, normal)
    circle_res = np.linalg.norm(in_plane, axis=1) - radius
    return CircleFit(centre, radius, normal / np.linalg.norm(normal), plane_res, circle_res)
