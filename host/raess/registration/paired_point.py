"""Paired-point rigid registration, NDI tracker -> robot base (paper 1 eqs. 4-10).

Given the same fiducials measured by the tracker (``N_i``, eq. 4) and by the robot (``U_i``), find R, T
minimising eq. 6, ``sum ||U_i - (R N_i + T)||^2``. The centroids are removed (eq. 7), the 3x3 correlation
``G = sum n_i u_i^T`` is decomposed, ``G = U S V^T`` and ``R = V U^T`` (eq. 9; the paper's eq. 8 prints the
cross term garbled as ``-2RG``: it is ``-2 trace(R G)``). Eq. 9 alone can return a reflection (det R = -1)
for planar or noisy sets; we use the standard fix ``R = V diag(1, 1, det(V U^T)) U^T`` (Arun 1987 /
Umeyama 1991 / Fitzpatrick's Handbook ch. 8), as scikit-surgerycore's ``orthogonal_procrustes`` does.

FRE is reported but is not accuracy (Fitzpatrick 2009: FRE and TRE are uncorrelated); :meth:`Registration.
tre_mm` estimates the expected TRE at a target from the fiducial localisation error (Fitzpatrick, West &
Maurer 1998, eq. 46).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from raess.registration.transforms import apply, as_points, make_transform

MIN_POINTS = 3


class RegistrationError(ValueError):
    """The point sets cannot give a well-defined rigid registration; the message says why."""


def check_pairs(moving: np.ndarray, fixed: np.ndarray, collinear_tol: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Validate two corresponding point sets; return them as (N, 3) arrays or raise RegistrationError.

    Refuses fewer than 3 points, unequal counts, and (near-)collinear sets: a set whose second principal
    extent is below ``collinear_tol`` times its first leaves the rotation about its line undetermined.
    """
    try:
        m = as_points(moving, "NDI (moving) points")
        f = as_points(fixed, "robot (fixed) points")
    except ValueError as exc:
        raise RegistrationError(str(exc)) from None
    if m.shape[0] != f.shape[0]:
        raise RegistrationError(f"unequal point counts: {m.shape[0]} NDI points but {f.shape[0]} robot points")
    if m.shape[0] < MIN_POINTS:
        raise RegistrationError(f"need at least {MIN_POINTS} point pairs for a rigid registration, got {m.shape[0]}")
    for name, p in (("NDI", m), ("robot", f)):
        s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
        if s[0] < 1e-9:
            raise RegistrationError(f"{name} points all coincide: no registration possible")
        if s[1] < collinear_tol * s[0]:
            raise RegistrationError(
                f"{name} points are (nearly) collinear (second/first principal extent {s[1] / s[0]:.2g} < "
                f"{collinear_tol:g}): the rotation about their line is undetermined; add points off the line"
            )
    return m, f


def rigid_fit(moving: np.ndarray, fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares R, t with ``fixed ~ R @ moving + t`` (paper 1 eqs. 7-9, with the reflection fix).

    No validation: callers use :func:`register_points` (or :func:`check_pairs` first).
    """
    n_bar = moving.mean(axis=0)  # eq. 7: n
    u_bar = fixed.mean(axis=0)  # eq. 7: u
    G = (moving - n_bar).T @ (fixed - u_bar)  # eq. 8: G = sum n_i u_i^T
    U, _, Vt = np.linalg.svd(G)  # eq. 9: [U, S, V] = SVD(G)
    V = Vt.T
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(V @ U.T)) or 1.0])  # reflection fix
    R = V @ D @ U.T  # eq. 9: R = V U^T (with D)
    t = u_bar - R @ n_bar  # eq. 9: T = -R n + u
    return R, t


def principal_axes_rms(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centroid, principal axes as columns, RMS distance of the points from each axis)."""
    c = points.mean(axis=0)
    q = points - c
    _, vecs = np.linalg.eigh(q.T @ q / len(points))
    f = np.array([np.sqrt(np.mean(np.sum(np.cross(q, vecs[:, k]) ** 2, axis=1))) for k in range(3)])
    return c, vecs, f


def tre_from_fle(fiducials: np.ndarray, fle_rms_mm: float, target: np.ndarray) -> float:
    """Expected RMS TRE at ``target`` for isotropic FLE (Fitzpatrick, West & Maurer 1998, eq. 46).

    ``TRE^2(r) = FLE^2 / N * (1 + 1/3 * sum_k d_k^2 / f_k^2)``: d_k is the target's distance from the
    fiducials' k-th principal axis, f_k the fiducials' RMS distance from it.
    """
    p = as_points(fiducials, "fiducials")
    c, axes, f = principal_axes_rms(p)
    r = np.asarray(target, float).reshape(3) - c
    d2 = np.array([np.sum(np.cross(r, axes[:, k]) ** 2) for k in range(3)])
    return float(np.sqrt(fle_rms_mm**2 / len(p) * (1.0 + np.sum(d2 / f**2) / 3.0)))


@dataclass(frozen=True)
class RansacOptions:
    """Outlier rejection: a pair whose residual exceeds ``threshold_mm`` under the best minimal-set fit is an
    outlier. At most ``max_subsets`` 3-point subsets are tried (all of them when there are fewer)."""

    threshold_mm: float = 2.0
    max_subsets: int = 500
    seed: int = 0
    min_inliers: int = 3


@dataclass(frozen=True)
class Registration:
    """``transform`` maps NDI coordinates into robot coordinates (T_NDItoUR of paper 1 eq. 10)."""

    transform: np.ndarray  # 4x4
    fre_mm: float  # RMS residual over the inliers
    residuals_mm: np.ndarray  # (N,) per input pair, outliers included
    inliers: np.ndarray  # (N,) bool
    fiducials_robot: np.ndarray  # the inlier fiducials in the robot frame (for TRE estimates)
    fle_rms_mm: float  # FLE used for TRE estimates (given, or estimated from FRE)
    fle_estimated: bool  # True if fle_rms_mm was estimated from the FRE

    @property
    def rotation(self) -> np.ndarray:
        return self.transform[:3, :3]

    @property
    def translation(self) -> np.ndarray:
        return self.transform[:3, 3]

    def apply(self, points_ndi: np.ndarray) -> np.ndarray:
        return apply(self.transform, points_ndi)

    def tre_mm(self, target_robot: np.ndarray) -> float:
        """Expected RMS target registration error at a point given in robot coordinates (Fitzpatrick 1998)."""
        return tre_from_fle(self.fiducials_robot, self.fle_rms_mm, target_robot)


def _residuals(R: np.ndarray, t: np.ndarray, moving: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    return np.linalg.norm(fixed - (moving @ R.T + t), axis=1)


def _ransac_inliers(m: np.ndarray, f: np.ndarray, opt: RansacOptions, collinear_tol: float) -> np.ndarray:
    n = len(m)
    if n > 60:
        rng = np.random.default_rng(opt.seed)
        subsets = (tuple(rng.choice(n, 3, replace=False)) for _ in range(opt.max_subsets))
    else:
        combos = list(itertools.combinations(range(n), 3))
        if len(combos) > opt.max_subsets:
            rng = np.random.default_rng(opt.seed)
            combos = [combos[i] for i in rng.choice(len(combos), opt.max_subsets, replace=False)]
        subsets = iter(combos)
    best: tuple[int, float] = (-1, np.inf)
    best_mask = np.zeros(n, bool)
    for idx in subsets:
        sel = list(idx)
        s = np.linalg.svd(m[sel] - m[sel].mean(axis=0), compute_uv=False)
        if s[0] < 1e-9 or s[1] < collinear_tol * s[0]:
            continue
        R, t = rigid_fit(m[sel], f[sel])
        res = _residuals(R, t, m, f)
        mask = res <= opt.threshold_mm
        score = (int(mask.sum()), float(np.sum(res[mask] ** 2)))
        if score[0] > best[0] or (score[0] == best[0] and score[1] < best[1]):
            best, best_mask = score, mask
    if best[0] < max(opt.min_inliers, MIN_POINTS):
        raise RegistrationError(
            f"RANSAC: no rigid fit explains at least {max(opt.min_inliers, MIN_POINTS)} of {n} pairs within "
            f"{opt.threshold_mm} mm (best: {max(best[0], 0)}); check the correspondences or the threshold"
        )
    # refit on the consensus set, then re-classify once with the refined transform
    R, t = rigid_fit(m[best_mask], f[best_mask])
    mask = _residuals(R, t, m, f) <= opt.threshold_mm
    return mask if mask.sum() >= best[0] else best_mask


def register_points(
    ndi_points: np.ndarray,
    robot_points: np.ndarray,
    *,
    fle_rms_mm: float | None = None,
    collinear_tol: float = 0.01,
    ransac: RansacOptions | None = None,
) -> Registration:
    """Rigid registration NDI -> robot from corresponding points (paper 1 eqs. 4-10).

    ``fle_rms_mm``: the RMS fiducial localisation error of a pair (tracker and robot combined, e.g.
    ``sqrt(tracker.noise_rms_mm^2 + 0.1^2)``). Without it the FLE is estimated from the FRE with
    ``E[FRE^2] = (1 - 2/N) FLE^2`` (Fitzpatrick 1998, eq. 10), which is only a rough guide.
    ``ransac``: reject outlier pairs first (the registration then uses the inliers only).
    """
    m, f = check_pairs(ndi_points, robot_points, collinear_tol)
    if fle_rms_mm is not None and not (np.isfinite(fle_rms_mm) and fle_rms_mm >= 0):
        raise RegistrationError(f"fle_rms_mm must be a finite non-negative number, got {fle_rms_mm}")
    mask = np.ones(len(m), bool) if ransac is None else _ransac_inliers(m, f, ransac, collinear_tol)
    mi, fi = check_pairs(m[mask], f[mask], collinear_tol)
    R, t = rigid_fit(mi, fi)
    res = _residuals(R, t, m, f)
    fre = float(np.sqrt(np.mean(res[mask] ** 2)))
    n = int(mask.sum())
    estimated = fle_rms_mm is None
    # E[FRE^2] = (1 - 2/N) FLE^2 (Fitzpatrick 1998, eq. 10); N >= 3 here
    fle = fre * np.sqrt(n / (n - 2)) if estimated else float(fle_rms_mm)
    return Registration(make_transform(R, t), fre, res, mask, fi, float(fle), estimated)
