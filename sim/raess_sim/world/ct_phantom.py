"""A phantom built from a CT, so planned paths (paper 2) and the simulated world agree.

The CT is thresholded as the planner does (paper 2 eq. 1, ``planning.threshold_hu``) and turned into a
signed distance field in millimetres (positive in air: the distance to the nearest tissue; negative in
tissue: the depth), with the voxel spacing kept (scipy's Euclidean distance transform). A sphere of radius
r at p has pushed ``r - sdf(p)`` into tissue; the push-back direction is the field's gradient.

Placement: the CT is rigidly placed in the world by ``world_from_ct`` (4x4, mm); with the default, the CT's
axes are the world's and a chosen CT point (e.g. the planner's start, in front of the nostril) lands on
the scene's nostril. The same transform maps a planned path into robot coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from raess.planning.grid import binarise
from raess.planning.volume import Volume
from scipy import ndimage


@dataclass
class CTPhantom:
    volume: Volume
    world_from_ct: np.ndarray = field(default_factory=lambda: np.eye(4))
    threshold_hu: float = -400.0
    _sdf: np.ndarray = field(init=False, repr=False)
    _ct_from_world: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        free = binarise(self.volume, self.threshold_hu)  # [z, y, x], True = air
        sp = self.volume.spacing_zyx
        outside = ndimage.distance_transform_edt(free, sampling=sp)
        inside = ndimage.distance_transform_edt(~free, sampling=sp)
        self._sdf = (outside - inside).astype(np.float32)
        self._ct_from_world = np.linalg.inv(self.world_from_ct)

    @classmethod
    def placed_at(cls, volume: Volume, ct_point_mm: np.ndarray, world_point_mm: np.ndarray, **kw: float) -> CTPhantom:
        """The CT with its axes along the world's and ``ct_point_mm`` at ``world_point_mm``."""
        t = np.eye(4)
        t[:3, 3] = np.asarray(world_point_mm, float) - np.asarray(ct_point_mm, float)
        return cls(volume, t, **kw)

    def _sample(self, p_ct_mm: np.ndarray) -> float:
        ijk = (np.asarray(p_ct_mm) - np.asarray(self.volume.origin)) / np.asarray(self.volume.spacing)
        coords = np.array([[ijk[2]], [ijk[1]], [ijk[0]]])  # [z, y, x] order of the array
        # outside the scan is unknown, usually air in front of the face: report it as far from tissue
        return float(ndimage.map_coordinates(self._sdf, coords, order=1, mode="constant", cval=1e3)[0])

    def signed_distance(self, p_world_mm: np.ndarray) -> float:
        p_ct = (self._ct_from_world @ np.append(np.asarray(p_world_mm, float), 1.0))[:3]
        return self._sample(p_ct)

    def penetration(self, p_world: np.ndarray, radius_mm: float = 0.0) -> tuple[float, np.ndarray]:
        """Indentation (mm) of a sphere of ``radius_mm`` at p into tissue, and the push-back direction."""
        d = self.signed_distance(p_world)
        depth = radius_mm - d
        if depth <= 0:
            return 0.0, np.zeros(3)
        h = 0.5 * min(self.volume.spacing)
        grad = np.array([
            self.signed_distance(np.asarray(p_world) + h * e) - self.signed_distance(np.asarray(p_world) - h * e)
            for e in np.eye(3)
        ]) / (2 * h)  # fmt: skip
        n = np.linalg.norm(grad)
        return float(depth), (grad / n if n > 1e-9 else np.zeros(3))
