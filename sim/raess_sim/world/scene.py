"""Where things are in the simulated operating room.

The world frame is the robot's base frame, in millimetres. The NDI camera looks at the patient's head
from about 1.1 m (inside the Vicra's 557-1336 mm volume); the nasal phantom is placed below the robot's
home TCP, its axis pointing down into the head (patient supine). Markers are rigid offsets: the
endoscope marker on the scope holder (in the TCP frame), the reference marker on the head clamp.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from raess.geometry import rotvec_to_matrix, transform


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-from-world transform of an NDI sensor at ``eye`` whose -z axis points at ``target``."""
    z = np.asarray(eye, float) - np.asarray(target, float)
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    world_from_cam = transform(np.column_stack([x, y, z]), np.asarray(eye, float))
    return np.linalg.inv(world_from_cam)


@dataclass
class Scene:
    nostril_mm: np.ndarray  # O, nostril centre in the world
    nasal_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    camera_distance_mm: float = 1100.0
    camera_direction: np.ndarray = field(default_factory=lambda: np.array([-700.0, 300.0, 800.0]))
    endoscope_marker_in_tcp: np.ndarray = field(default_factory=lambda: transform(np.eye(3), [0.0, 45.0, -160.0]))
    reference_offset_mm: np.ndarray = field(default_factory=lambda: np.array([60.0, -40.0, 30.0]))
    cam_from_world: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        eye = self.nostril_mm + np.array([-700.0, 300.0, 800.0])
        eye = (
            self.nostril_mm + (eye - self.nostril_mm) / np.linalg.norm(eye - self.nostril_mm) * self.camera_distance_mm
        )
        self.cam_from_world = look_at(eye, self.nostril_mm, np.array([0.0, 0.0, 1.0]))

    @classmethod
    def placement(cls, nostril_mm: np.ndarray, seed: int) -> Scene:
        """Camera placement ``seed`` (0: the default): another direction and distance inside the volume."""
        if seed == 0:
            return cls(nostril_mm=nostril_mm)
        rng = np.random.default_rng(seed)
        az, el = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(35, 65))
        direction = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        return cls(nostril_mm=nostril_mm, camera_distance_mm=float(rng.uniform(800, 1250)), camera_direction=direction)

    def truth(self) -> dict[str, list]:
        """Ground truth for reports: where the camera is (world = robot base frame, mm)."""
        return {"cam_from_world": self.cam_from_world.tolist(), "nostril_mm": self.nostril_mm.tolist(),
                "nasal_axis": self.nasal_axis.tolist()}  # fmt: skip

    def to_camera(self, world_pose: np.ndarray) -> np.ndarray:
        return self.cam_from_world @ world_pose

    def reference_pose(self) -> np.ndarray:
        return transform(np.eye(3), self.nostril_mm + self.reference_offset_mm)

    def tcp_matrix(self, tcp_pose_m: np.ndarray) -> np.ndarray:
        """UR pose [x, y, z (m), rx, ry, rz] -> 4x4 in mm (cached: the world asks at 1 kHz for a pose
        that changes at the servo rate)."""
        p = np.asarray(tcp_pose_m, float)
        key = p.tobytes()
        cached = getattr(self, "_tcp_cache", None)
        if cached is None or cached[0] != key:
            cached = (key, transform(rotvec_to_matrix(p[3:]), p[:3] * 1000.0))
            self._tcp_cache = cached
        return cached[1].copy()
