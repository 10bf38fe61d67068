"""Small rigid-body helpers shared by host and simulator (UR poses use rotation vectors)."""

from __future__ import annotations

import numpy as np


def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: a UR [rx, ry, rz] rotation vector -> rotation matrix."""
    rv = np.asarray(rv, float)
    theta = float(np.linalg.norm(rv))
    if theta < 1e-12:
        return np.eye(3)
    k = rv / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def transform(rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """A 4x4 homogeneous transform from a rotation and a translation."""
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = trans
    return t
