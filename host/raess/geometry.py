"""Small rigid-body helpers shared by host and simulator (UR poses use rotation vectors).

Written out rather than through scipy's ``Rotation``: the control loop converts every cycle at 500 Hz, and
``Rotation.from_matrix(...).as_rotvec()`` cost ~9 % of its cycle (py-spy); these are a few flops each.
"""

from __future__ import annotations

import math

import numpy as np


def xyz(v: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector as three Python floats: the loop's per-cycle geometry works in scalars, where numpy's
    per-call overhead on 3-vectors was most of the cost (``raess bench cycle``)."""
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else (float(c) for c in v)
    return x, y, z


def norm3(v: np.ndarray) -> float:
    """The length of a 3-vector. ``np.linalg.norm`` spends ~1.7 us per call on dispatch (measured here), and
    the control loop takes ~35 lengths a cycle at 500 Hz (``raess bench cycle``)."""
    return math.hypot(*xyz(v))


def finite3(v: np.ndarray) -> bool:
    """Every component of a 3-vector is finite (``np.all(np.isfinite(v))`` costs ~5 us per call here)."""
    x, y, z = xyz(v)
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product of two 3-vectors (``np.cross`` costs ~10 us of broadcasting machinery per call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: a UR [rx, ry, rz] rotation vector -> rotation matrix (written out in scalars:
    the loop converts twice a cycle, and the matrix form cost ~10 us of numpy calls each)."""
    x, y, z = (float(v) for v in np.asarray(rv, float).reshape(3))
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-12:
        return np.eye(3)
    x, y, z = x / theta, y / theta, z / theta
    s, c = math.sin(theta), math.cos(theta)
    t = 1.0 - c
    return np.array([
        [c + t * x * x, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, c + t * y * y, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, c + t * z * z],
    ])  # fmt: skip


def matrix_to_rotvec(r: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix -> rotation vector with angle in [0, pi] (the logarithm map of SO(3))."""
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    sin_th = math.sqrt(float(w @ w)) / 2.0
    # atan2 of both parts, not acos of the trace: acos loses small angles (cos(1e-9) == 1.0 in doubles)
    th = math.atan2(sin_th, (float(r[0, 0] + r[1, 1] + r[2, 2]) - 1.0) / 2.0)
    if th < math.pi - 1e-4:
        return w * (th / (2 * sin_th)) if sin_th > 1e-300 else w / 2.0  # th / (2 sin th) -> 1/2
    # Near pi sin(th) carries no precision: the axis from the symmetric part, (R + R^T)/2 = c I + (1 - c) k k^T
    # (exact for any th), the sign from the (small) antisymmetric part.
    c = math.cos(th)
    kk = ((r + r.T) / 2.0 - c * np.eye(3)) / (1.0 - c)
    i = int(np.argmax(np.diag(kk)))
    axis = kk[:, i] / math.sqrt(max(kk[i, i], 1e-300))
    axis /= np.linalg.norm(axis)
    if float(np.dot(axis, w)) < 0:
        axis = -axis
    return axis * th


def transform(rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """A 4x4 homogeneous transform from a rotation and a translation."""
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = trans
    return t
