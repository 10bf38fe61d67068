"""The clearance field: distance in mm from each airway voxel centre to the nearest tissue voxel centre.

Paper 2, III.B.5 notes the endoscope tip is not a point (diameter D). A Euclidean distance transform with the
voxel spacing (scipy's ``distance_transform_edt(sampling=...)``) gives, per voxel, exactly the radius of the
largest bounding sphere of eq. 21 that holds no tissue voxel: a tip of radius R = D/2 fits at a voxel iff its
clearance is >= R. Non-airway voxels (tissue and air not connected to the start) have clearance 0.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def clearance_field(airway: np.ndarray, spacing_zyx: tuple[float, float, float]) -> np.ndarray:
    """Float32 clearance (mm) of an airway mask indexed [z, y, x]; 0 outside the airway.

    The volume's border is not treated as tissue (beyond the scan is unknown, usually air in front of the
    face)."""
    if not airway.any():
        return np.zeros(airway.shape, np.float32)
    return ndimage.distance_transform_edt(airway, sampling=spacing_zyx).astype(np.float32)
