"""A synthetic nasal CT for planned-path runs (paper 2, III.A's input, made to measure), written as NIfTI.

The real head CT of Debian's invesalius-examples is narrower than the configured 4 mm sinus endoscope
(its nostril-to-sphenoid bottleneck admits ~1.7 mm, see the planning tests), so an end-to-end execution
with the robot's own scope needs a passage it fits. This one has, in CT millimetres (x, y, z; z up, out of
the face, so with the world's default placement the CT's -z is the world's nasal axis):

* air above the face plane z = ``FACE_Z_MM`` (in front of the face, where the endoscope approaches from);
* a nostril funnel (radius 6 mm at the face, the world's traced rim) narrowing to a 4.5 mm passage that
  runs straight into the head for 45 mm (beyond the hyperboloid's Z_lim = 40 mm), then bends 8 mm
  sideways over 21 mm of depth into a sinus-like chamber (radius 6 mm): the target;
* soft tissue (+40 HU) elsewhere, bone (+700 HU) from 3 mm behind the mucosa.

``FIDUCIALS_CT_MM`` are registration markers on a head frame above the face (a lab's fiducial frame or
skin markers): their CT coordinates are known, and the surgeon touches them with the tracked pointer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

SPACING_MM = (0.5, 0.5, 0.8)  # (x, y, z), anisotropic like a clinical head CT
SHAPE_XYZ = (80, 80, 120)
ORIGIN_MM = (-20.0, -20.0, -80.0)  # voxel (0, 0, 0); the nostril centre is the CT origin (0, 0, 0)
FACE_Z_MM = 0.0
START_VOXEL = (40, 40, 100)  # the nostril centre, on the face plane
TARGET_VOXEL = (56, 40, 15)  # the chamber's centre
FIDUCIALS_CT_MM = np.array([
    [16.0, 12.0, 4.0], [-15.0, 13.0, 9.0], [-14.0, -15.0, 3.0], [15.0, -14.0, 12.0], [0.0, 18.0, 22.0],
    [2.0, -17.0, 28.0],
])  # fmt: skip


def _centreline(step_mm: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """Dense centreline samples (mm) and the passage radius at each."""
    depth = np.arange(0.0, 45.0, step_mm)
    straight = np.column_stack([np.zeros_like(depth), np.zeros_like(depth), FACE_Z_MM - depth])
    s = np.linspace(0.0, 1.0, 120)
    bend = np.column_stack([8.0 * (3 * s**2 - 2 * s**3), np.zeros_like(s), FACE_Z_MM - 45.0 - 21.0 * s])
    pts = np.vstack([straight, bend])
    d = FACE_Z_MM - pts[:, 2]
    radius = np.where(d < 10.0, 6.0 - 0.15 * d, 4.5)
    return pts, radius


def nasal_ct_hu() -> np.ndarray:
    """The HU volume, indexed [z, y, x] (int16)."""
    nx, ny, nz = SHAPE_XYZ
    sx, sy, sz = SPACING_MM
    z, y, x = np.meshgrid(*(o + np.arange(n) * s for o, n, s in zip(ORIGIN_MM[::-1], (nz, ny, nx),
                                                                    (sz, sy, sx), strict=True)),
                          indexing="ij")  # fmt: skip
    pts = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    line, radius = _centreline()
    dist, idx = cKDTree(line).query(pts)
    air = (dist <= radius[idx]).reshape(z.shape)
    chamber = np.array([8.0, 0.0, FACE_Z_MM - 68.0])
    air |= ((x - chamber[0]) ** 2 + (y - chamber[1]) ** 2 + (z - chamber[2]) ** 2) <= 6.0**2
    air |= z > FACE_Z_MM
    depth = ndimage.distance_transform_edt(~air, sampling=(sz, sy, sx))
    hu = np.where(air, -1000, np.where(depth > 3.0, 700, 40))
    return hu.astype(np.int16)


def write_nasal_ct(path: str | Path) -> Path:
    """Write the synthetic CT as NIfTI (data [x, y, z], affine = spacing and origin); returns the path."""
    import nibabel as nib

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    affine = np.diag([*SPACING_MM, 1.0])
    affine[:3, 3] = ORIGIN_MM
    nib.save(nib.Nifti1Image(np.ascontiguousarray(nasal_ct_hu().transpose(2, 1, 0)), affine), str(p))
    return p
