"""The binarised 3-D grid map (paper 2, III.A, eq. 1) and the airway connected to the start.

Eq. 1 marks a voxel as barrier (255) where its value is at or above ``V_threshold`` and free (0) below.
Here ``free`` is True for air (HU < threshold); only the free component 26-connected to the start voxel
(the A* neighbourhood) is kept as the airway, so air pockets elsewhere count as obstacle. The voxel
spacing is kept exactly (the Volume's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from raess.planning.volume import Volume

DEFAULT_THRESHOLD_HU = -400.0  # air/soft-tissue boundary (air -1000 HU, mucosa and fat above -200 HU)


@dataclass(frozen=True)
class Grid:
    volume: Volume
    threshold_hu: float
    free: np.ndarray  # [z, y, x] bool: air below the threshold (eq. 1's 0), all components
    airway: np.ndarray  # [z, y, x] bool: the free component connected to the start

    @property
    def spacing_zyx(self) -> tuple[float, float, float]:
        return self.volume.spacing_zyx


def binarise(volume: Volume, threshold_hu: float = DEFAULT_THRESHOLD_HU) -> np.ndarray:
    """Eq. 1: free (True) where HU < threshold, barrier (False) where HU >= threshold."""
    return np.asarray(volume.hu) < threshold_hu


def airway_component(free: np.ndarray, start_zyx: tuple[int, int, int]) -> np.ndarray:
    """The free voxels 26-connected to ``start_zyx`` (empty if the start is not free)."""
    if not free[start_zyx]:
        return np.zeros_like(free, dtype=bool)
    labels, _ = ndimage.label(free, structure=np.ones((3, 3, 3), bool))
    return labels == labels[start_zyx]


def build_grid(volume: Volume, start_zyx: tuple[int, int, int], threshold_hu: float = DEFAULT_THRESHOLD_HU) -> Grid:
    free = binarise(volume, threshold_hu)
    return Grid(volume, float(threshold_hu), free, airway_component(free, start_zyx))
