"""A CT volume in Hounsfield units with its voxel geometry (paper 2, III.A).

The array is indexed ``[z, y, x]`` (slice, row, column: C order, as DICOM series and InVesalius store it);
everything a user sees — voxel indices, spacing, origin, millimetres — is in ``(x, y, z)`` order. CT
millimetres are ``origin + index * spacing`` per axis (the inverse of eqs. 15-17); direction cosines are
taken as the identity (axis-aligned scans), which is what the paper's eqs. 15-17 assume.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Volume:
    hu: np.ndarray  # [z, y, x], Hounsfield units (float32 or int16)
    spacing: tuple[float, float, float]  # (x, y, z) mm
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)  # (x, y, z) mm of voxel (0, 0, 0)
    source: Path | None = None

    def __post_init__(self) -> None:
        if self.hu.ndim != 3:
            raise ValueError(f"{self.name}: a CT volume needs 3 dimensions, got shape {self.hu.shape}")
        if len(self.spacing) != 3 or not all(np.isfinite(s) and s > 0 for s in self.spacing):
            raise ValueError(f"{self.name}: voxel spacing must be three positive numbers, got {self.spacing}")

    @property
    def name(self) -> str:
        return str(self.source) if self.source else "<volume>"

    @property
    def shape_xyz(self) -> tuple[int, int, int]:
        nz, ny, nx = self.hu.shape
        return nx, ny, nz

    @property
    def spacing_zyx(self) -> tuple[float, float, float]:
        sx, sy, sz = self.spacing
        return sz, sy, sx

    def voxel_to_mm(self, ijk: np.ndarray) -> np.ndarray:
        """Voxel indices ``(x, y, z)`` (N×3 or 3) to CT millimetres."""
        return np.asarray(self.origin) + np.asarray(ijk, float) * np.asarray(self.spacing)

    def mm_to_voxel(self, xyz: np.ndarray) -> np.ndarray:
        """CT millimetres to the nearest voxel indices ``(x, y, z)`` (eqs. 15-17, INT() as rounding)."""
        return np.rint((np.asarray(xyz, float) - np.asarray(self.origin)) / np.asarray(self.spacing)).astype(np.int64)

    def contains_voxel(self, ijk: np.ndarray) -> bool:
        return bool(np.all(np.asarray(ijk) >= 0) and np.all(np.asarray(ijk) < np.asarray(self.shape_xyz)))


def xyz_to_zyx(ijk: np.ndarray) -> tuple[int, int, int]:
    x, y, z = (int(v) for v in ijk)
    return z, y, x
