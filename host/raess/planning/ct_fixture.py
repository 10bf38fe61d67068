"""The CT as a forbidden virtual fixture (paper 1's future work; paper 2, III.B.5's clearance): inside the
nose, beyond the hyperboloid's Z_lim, the clearance field limits the robot's speed.

With the tip at clearance c (distance to the nearest tissue voxel centre, mm) and the scope radius R, the
depth into the buffer layer is d = c - R: at d >= buffer the tip is in the safe layer (V_0); in the buffer
layer the allowed speed falls linearly, V_0 * d / buffer (the ratio k = 1 - d / buffer, as paper 1's
Fig. 2); at d <= 0 (the scope's surface touches the mucosa) it is zero, and :meth:`CTFixture.constrain`
removes the velocity component towards the tissue (down the clearance gradient). The tip is looked up
through a CT -> robot transform (robot coordinates in, CT millimetres for the look-up). Outside the CT the
fixture is inactive (allows V_0, the other fixtures still apply).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from raess.fixtures.base import EndoscopeState, SpeedLimit
from raess.planning.transform import check_rigid
from raess.planning.volume import Volume


class CTFixture:
    name = "ct"

    def __init__(
        self,
        volume: Volume,
        clearance: np.ndarray,
        T_robot_ct: np.ndarray,
        scope_diameter_mm: float,
        buffer_mm: float = 2.0,
        v0_mm_s: float = 20.0,
    ) -> None:
        if clearance.shape != volume.hu.shape:
            raise ValueError(f"clearance shape {clearance.shape} != CT shape {volume.hu.shape}")
        if buffer_mm <= 0 or v0_mm_s < 0 or scope_diameter_mm <= 0:
            raise ValueError("CT fixture: buffer and scope diameter must be > 0, V_0 >= 0")
        self.volume = volume
        self.clearance = np.asarray(clearance, np.float32)
        self.T_robot_ct = check_rigid(T_robot_ct, "CT->robot transform")
        self.T_ct_robot = np.linalg.inv(self.T_robot_ct)
        self.radius = scope_diameter_mm / 2.0
        self.buffer = float(buffer_mm)
        self.v0 = float(v0_mm_s)

    def _ct_index(self, tip_robot: np.ndarray) -> np.ndarray:
        p_ct = self.T_ct_robot[:3, :3] @ np.asarray(tip_robot, float) + self.T_ct_robot[:3, 3]
        ijk = (p_ct - np.asarray(self.volume.origin)) / np.asarray(self.volume.spacing)
        return ijk[::-1]  # (z, y, x) fractional index

    def clearance_at(self, tip_robot: np.ndarray) -> float | None:
        """Clearance (mm, trilinear) at a robot-frame point; None outside the CT."""
        zyx = self._ct_index(tip_robot)
        if np.any(zyx < 0) or np.any(zyx > np.asarray(self.clearance.shape) - 1):
            return None
        return float(ndimage.map_coordinates(self.clearance, zyx[:, None], order=1)[0])

    def gradient(self, tip_robot: np.ndarray, h_mm: float = 0.5) -> np.ndarray:
        """Clearance gradient in the robot frame (central differences along the robot axes)."""
        g = np.zeros(3)
        for k in range(3):
            e = np.zeros(3)
            e[k] = h_mm
            a, b = self.clearance_at(tip_robot + e), self.clearance_at(tip_robot - e)
            if a is not None and b is not None:
                g[k] = (a - b) / (2 * h_mm)
        return g

    def limit(self, state: EndoscopeState) -> SpeedLimit:
        c = self.clearance_at(state.tip_mm)
        if c is None:
            return SpeedLimit(self.v0, "ct", "inactive", detail="tip outside the CT")
        d = c - self.radius
        detail = f"clearance {c:.2f} mm, scope radius {self.radius:.2f} mm"
        if d >= self.buffer:
            return SpeedLimit(self.v0, "ct", "safe", ratio=0.0, detail=detail)
        if d > 0:
            k = 1.0 - d / self.buffer
            return SpeedLimit(self.v0 * d / self.buffer, "ct", "buffer", ratio=k, detail=detail)
        return SpeedLimit(0.0, "ct", "danger", ratio=1.0, detail=detail)

    def constrain(self, state: EndoscopeState, velocity_mm_s: np.ndarray) -> np.ndarray:
        v = np.asarray(velocity_mm_s, float)
        c = self.clearance_at(state.tip_mm)
        if c is None or c - self.radius > 0:
            return v
        g = self.gradient(state.tip_mm)
        n = np.linalg.norm(g)
        if n == 0:
            return np.zeros(3)  # no direction out of the tissue known: stop
        u = g / n
        towards = float(v @ u)
        return v - towards * u if towards < 0 else v
