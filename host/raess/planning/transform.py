"""Reading the CT -> robot registration: a 4x4 homogeneous rigid transform from a ``.npy`` or ``.json`` file
(a bare 4x4 list, or an object with one of the keys ``T_robot_ct``, ``matrix`` or ``transform``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


class TransformError(ValueError):
    """The transform file is unreadable or not a rigid 4x4 transform; the message names the file."""


def load_transform(path: str | Path) -> np.ndarray:
    p = Path(path)
    try:
        if p.suffix.lower() == ".npy":
            T = np.load(p, allow_pickle=False)
        else:
            data = json.loads(p.read_text())
            if isinstance(data, dict):
                key = next((k for k in ("T_robot_ct", "matrix", "transform") if k in data), None)
                if key is None:
                    raise TransformError(f"{p}: no T_robot_ct/matrix/transform key in the JSON object")
                data = data[key]
            T = np.asarray(data, dtype=float)
    except TransformError:
        raise
    except (OSError, ValueError, TypeError) as exc:
        raise TransformError(f"{p}: cannot read a 4x4 transform: {exc}") from None
    return check_rigid(T, str(p))


def check_rigid(T: np.ndarray, name: str = "transform", tol: float = 1e-4) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise TransformError(f"{name}: expected a finite 4x4 matrix, got shape {T.shape}")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=tol):
        raise TransformError(f"{name}: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=tol) or np.linalg.det(R) < 0:
        raise TransformError(f"{name}: the rotation part is not a proper rotation (orthonormal, det +1)")
    return T


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    p = np.atleast_2d(np.asarray(points, float))
    return p @ T[:3, :3].T + T[:3, 3]
