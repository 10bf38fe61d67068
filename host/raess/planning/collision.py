"""Collision detection of a path against the tissue with bounding spheres (paper 2, III.B.5, eqs. 15-21).

The endoscope tip is a sphere of radius R = D/2. :func:`bounding_sphere_check` is the paper's check: the
path is sampled every T = D/2; for each sample P the voxel Q = INT((P - origin)/spacing) (eqs. 15-17) and
the window Q ± INT(R/spacing) (eqs. 18-20, widened by one voxel because P lies between voxel centres) are
scanned, and a tissue voxel whose centre is closer than R to the ball's centre (eq. 21, measured from P
itself rather than from Q, which is stricter) is a collision.

:func:`certify_segments` proves a polyline collision-free between samples too: a tissue voxel centre is at
least sqrt(min(d_a, d_b)^2 - L^2/4) from every point of a segment a-b of length L whose end points are d_a,
d_b from it, so a segment with min(d_a, d_b)^2 >= R^2 + L^2/4 is clear along its whole length; segments
that do not meet this are halved until they do, or until a point inside R is found.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raess.planning.volume import Volume


class TissueMap:
    """Obstacle voxels (tissue, and air not connected to the airway) of a volume, for distance look-ups."""

    def __init__(self, volume: Volume, obstacle_zyx: np.ndarray) -> None:
        if obstacle_zyx.shape != volume.hu.shape:
            raise ValueError(f"obstacle mask shape {obstacle_zyx.shape} != volume shape {volume.hu.shape}")
        self.volume = volume
        self.obstacle = np.asarray(obstacle_zyx, bool)
        self.spacing = np.asarray(volume.spacing, float)  # (x, y, z)
        self.origin = np.asarray(volume.origin, float)
        self.shape_xyz = np.asarray(volume.shape_xyz)

    def distance(self, points_mm: np.ndarray, reach_mm: float) -> np.ndarray:
        """Distance (mm) from each point to the nearest obstacle voxel centre, exact up to ``reach_mm``;
        ``inf`` where no obstacle voxel lies within ``reach_mm`` (outside the volume counts as free)."""
        pts = np.atleast_2d(np.asarray(points_mm, float))
        out = np.full(len(pts), np.inf)
        if not len(pts):
            return out
        half = np.ceil(reach_mm / self.spacing).astype(int) + 1  # eqs. 18-20, + 1 for P off the voxel centre
        axes = [np.arange(-h, h + 1) for h in half]
        off = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)  # (K, 3) in (x, y, z)
        q = np.rint((pts - self.origin) / self.spacing).astype(np.int64)  # eqs. 15-17
        for lo in range(0, len(pts), 256):  # bounded memory: 256 points x K offsets at a time
            idx = q[lo : lo + 256, None, :] + off[None]  # (n, K, 3)
            inside = np.all((idx >= 0) & (idx < self.shape_xyz), axis=-1)
            ic = np.clip(idx, 0, self.shape_xyz - 1)
            hit = inside & self.obstacle[ic[..., 2], ic[..., 1], ic[..., 0]]
            centres = self.origin + idx * self.spacing
            d = np.linalg.norm(centres - pts[lo : lo + 256, None, :], axis=-1)  # eq. 21
            d = np.where(hit & (d <= reach_mm), d, np.inf)
            out[lo : lo + 256] = d.min(axis=1)
        return out


@dataclass(frozen=True)
class CollisionReport:
    samples_mm: np.ndarray  # (M, 3) ball centres
    segment: np.ndarray  # (M,) index of the path segment each sample lies on
    distance_mm: np.ndarray  # (M,) nearest tissue voxel centre (inf: none within R)
    radius_mm: float
    step_mm: float

    @property
    def colliding(self) -> np.ndarray:
        return np.nonzero(self.distance_mm < self.radius_mm)[0]

    @property
    def ok(self) -> bool:
        return not len(self.colliding)


def sample_polyline(points_mm: np.ndarray, step_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step_mm`` of arc length along a polyline, plus its vertices; with their segment index."""
    p = np.asarray(points_mm, float)
    if len(p) < 2:
        return p.copy(), np.zeros(len(p), np.int64)
    seg_len = np.linalg.norm(np.diff(p, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.union1d(np.arange(0.0, cum[-1], step_mm), cum)
    seg = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(p) - 2)
    t = np.where(seg_len[seg] > 0, (s - cum[seg]) / np.where(seg_len[seg] > 0, seg_len[seg], 1.0), 0.0)
    return p[seg] + t[:, None] * (p[seg + 1] - p[seg]), seg


def bounding_sphere_check(
    points_mm: np.ndarray, tissue: TissueMap, diameter_mm: float, step_mm: float | None = None
) -> CollisionReport:
    """The paper's check (eqs. 15-21): bounding spheres of diameter D every T = D/2 along the path."""
    radius = diameter_mm / 2.0
    step = step_mm if step_mm is not None else diameter_mm / 2.0
    if step <= 0:
        raise ValueError(f"sampling interval must be > 0, got {step}")
    samples, seg = sample_polyline(points_mm, step)
    return CollisionReport(samples, seg, tissue.distance(samples, radius), radius, step)


def certify_segments(points_mm: np.ndarray, tissue: TissueMap, radius_mm: float, max_depth: int = 10) -> np.ndarray:
    """Per segment of the polyline: True if no point of it is closer than ``radius_mm`` to a tissue voxel
    centre (proved with the chord bound in the module docstring), False if that cannot be shown."""
    p = np.asarray(points_mm, float)
    n = len(p) - 1
    ok = np.zeros(max(n, 0), bool)
    if n <= 0:
        return ok
    r2 = radius_mm * radius_mm
    lengths = np.linalg.norm(np.diff(p, axis=0), axis=1)
    reach = float(np.sqrt(r2 + 0.25 * lengths.max() ** 2)) + 1e-9
    # float32 like the clearance field the search used, so a raw A* path certifies exactly as it was found
    d = tissue.distance(p, reach).astype(np.float32).astype(float)
    a, b, da, db, owner = p[:-1], p[1:], d[:-1], d[1:], np.arange(n)
    bad = np.zeros(n, bool)
    for _ in range(max_depth + 1):
        length = np.linalg.norm(b - a, axis=1)
        m = np.minimum(da, db)
        clear = m * m >= r2 + 0.25 * length * length
        hit = m < radius_mm
        bad[owner[hit]] = True
        todo = ~clear & ~hit & ~bad[owner]
        if not todo.any():
            break
        a, b, da, db, owner = a[todo], b[todo], da[todo], db[todo], owner[todo]
        mid = 0.5 * (a + b)
        dm = tissue.distance(mid, reach).astype(np.float32).astype(float)
        a, b = np.concatenate([a, mid]), np.concatenate([mid, b])
        da, db = np.concatenate([da, dm]), np.concatenate([dm, db])
        owner = np.concatenate([owner, owner])
    else:
        bad[owner] = True  # still unresolved at the depth limit: not proven clear
    ok[:] = ~bad
    return ok
