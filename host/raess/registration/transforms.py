"""Homogeneous 4x4 rigid transforms: build, invert, apply, check.

Naming: ``T_a_b`` maps coordinates in frame ``b`` into frame ``a`` (the pose of ``b`` seen from ``a``), so
``T_a_c = T_a_b @ T_b_c``. Paper 1 eq. 10 writes the NDI-to-robot registration in this form.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def as_points(points: np.ndarray | list, name: str = "points") -> np.ndarray:
    """``points`` as a finite (N, 3) float array, or a ValueError naming ``name``."""
    p = np.asarray(points, dtype=float)
    if p.ndim == 1 and p.shape[0] == 3:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected an (N, 3) array of points, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: contains NaN or infinite coordinates")
    return p


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a 3x3 rotation and a 3-vector translation (paper 1 eq. 10)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, float)
    T[:3, 3] = np.asarray(translation, float).reshape(3)
    return T


def check_transform(T: np.ndarray, name: str = "transform", tol: float = 1e-6) -> np.ndarray:
    """``T`` as a 4x4 float array if it is a proper rigid transform, else a ValueError naming ``name``."""
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 homogeneous transform, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{name}: contains NaN or infinite entries")
    if not np.allclose(M[3], [0, 0, 0, 1], atol=tol):
        raise ValueError(f"{name}: last row is {M[3].tolist()}, not [0, 0, 0, 1]")
    R = M[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: rotation block is not a proper rotation (det {np.linalg.det(R):.6f})")
    return M


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (uses R^T, not a general matrix inverse)."""
    R = T[:3, :3]
    t = T[:3, 3]
    return make_transform(R.T, -R.T @ t)


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N, 3) or (3,) points."""
    p = np.asarray(points, float)
    return p @ T[:3, :3].T + T[:3, 3]


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix, in degrees (0..180)."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def pose_difference(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(translation difference in mm, rotation difference in degrees) between two poses."""
    dt = float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]))
    return dt, rotation_angle_deg(T_a[:3, :3].T @ T_b[:3, :3])


def mean_transform(transforms: list[np.ndarray]) -> np.ndarray:
    """Rotation mean (scipy's chordal quaternion mean) and arithmetic mean translation of poses."""
    Rs = Rotation.from_matrix(np.array([T[:3, :3] for T in transforms]))
    t = np.mean([T[:3, 3] for T in transforms], axis=0)
    return make_transform(Rs.mean().as_matrix(), t)
