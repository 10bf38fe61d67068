"""Pose maths, measurement volumes and the default scripted scene of the simulated tracker.

Frame: the NDI position-sensor frame, millimetres. As on a real Polaris, the measurement volume lies
along the sensor's *negative* z axis (reported tool z is about -600 ... -2400 mm), so the distance from
the sensor is ``-z``.

Measurement volumes (our documented approximations of NDI's published "pyramid" volumes, modelled as a
frustum with a rectangular cross-section growing linearly with distance):

* Polaris Vicra: 557 mm to 1336 mm from the sensor, half-width 0.49 x distance, half-height
  0.35 x distance (about 1310 mm x 935 mm at the far end).
* Polaris Vega: 950 mm to 2400 mm, half-width 0.40 x distance, half-height 0.33 x distance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Pose = NDArray[np.float64]  # 4x4 homogeneous transform, translation in mm
PoseSource = Callable[[str, float], "Pose | None"]


@dataclass(frozen=True)
class MeasurementVolume:
    """A frustum along -z: ``near_mm <= -z <= far_mm``, ``|x| <= kx * -z``, ``|y| <= ky * -z``."""

    near_mm: float
    far_mm: float
    kx: float
    ky: float

    def contains(self, position: NDArray[np.float64]) -> bool:
        x, y, z = (float(v) for v in position[:3])
        d = -z
        return self.near_mm <= d <= self.far_mm and abs(x) <= self.kx * d and abs(y) <= self.ky * d


VICRA_VOLUME = MeasurementVolume(557.0, 1336.0, 0.49, 0.35)
VEGA_VOLUME = MeasurementVolume(950.0, 2400.0, 0.40, 0.33)


def quat_from_matrix(rot: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Unit quaternion (q0, qx, qy, qz) with q0 >= 0 of a 3x3 rotation matrix (Shepperd's method)."""
    m = np.asarray(rot, dtype=float)[:3, :3]
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    sign = -1.0 if q[0] < 0 else 1.0
    return (sign * q[0] / n, sign * q[1] / n, sign * q[2] / n, sign * q[3] / n)


def matrix_from_quat(q: tuple[float, float, float, float] | NDArray[np.float64]) -> NDArray[np.float64]:
    """3x3 rotation matrix of a (q0, qx, qy, qz) quaternion (normalised first)."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotvec_matrix(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix of a rotation vector (axis x angle in rad), Rodrigues' formula."""
    theta = float(np.linalg.norm(v))
    if theta < 1e-12:
        return np.eye(3)
    k = np.asarray(v, dtype=float) / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * (kx @ kx)


def make_pose(rotvec: tuple[float, float, float], position: tuple[float, float, float]) -> Pose:
    pose = np.eye(4)
    pose[:3, :3] = rotvec_matrix(np.asarray(rotvec, dtype=float))
    pose[:3, 3] = position
    return pose


DEFAULT_TOOLS = ("instrument", "endoscope", "reference")
_FIXED = {
    "endoscope": make_pose((0.0, 0.3, 0.1), (120.0, -30.0, -1050.0)),
    "reference": make_pose((0.2, 0.0, 0.0), (-150.0, 60.0, -1150.0)),
}


def default_pose_source(tool: str, t: float) -> Pose | None:
    """The default scene: a smooth scripted hand motion for ``instrument`` (Lissajous, +-60/40/40 mm
    around (0, 0, -1100) mm, slowly rocking orientation) and fixed poses for ``endoscope`` and
    ``reference``. All inside both the Vicra and the Vega volume. Unknown tools are never seen (None).
    """
    if tool == "instrument":
        w = 2 * math.pi
        pos = (
            60.0 * math.sin(w * 0.10 * t),
            40.0 * math.sin(w * 0.13 * t + 0.5),
            -1100.0 + 40.0 * math.sin(w * 0.07 * t),
        )
        rv = (0.3 * math.sin(w * 0.05 * t), 0.2 * math.sin(w * 0.08 * t), 0.5 + 0.4 * math.sin(w * 0.03 * t))
        return make_pose(rv, pos)
    fixed = _FIXED.get(tool)
    return None if fixed is None else fixed.copy()
