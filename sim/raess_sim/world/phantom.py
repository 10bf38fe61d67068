"""A nasal phantom: a nostril entrance of realistic size leading into a funnel-shaped cavity.

Paper 1 describes the nose as a "small entrance-large internal funnel-shaped space". The phantom is a
surface of revolution about the nasal axis n through the nostril centre O: the wall radius r(z) at depth
z along n starts at the nostril radius R_0 (adult nostril ~ 5-7 mm), widens like the hyperboloid the
fixture is fitted to (asymptote angle ``flare_deg``) up to ``cavity_radius_mm`` and then keeps that radius
to ``depth_mm``. Outside (z < 0) is the face: a plane through O normal to n with the nostril as its hole.

Geometry only: contact forces come from :mod:`raess_sim.world.tissue`. Key points on the rim serve the
registration and circle-fit procedures (paper 1 eq. 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _frame(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u), n


@dataclass
class NasalPhantom:
    centre_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # O, nostril centre (world, mm)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)  # n, pointing into the nose
    nostril_radius_mm: float = 6.0
    flare_deg: float = 30.0
    cavity_radius_mm: float = 14.0
    depth_mm: float = 80.0
    _u: np.ndarray = field(init=False, repr=False)
    _v: np.ndarray = field(init=False, repr=False)
    _n: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._u, self._v, self._n = _frame(np.asarray(self.axis, float))

    @property
    def normal(self) -> np.ndarray:
        return self._n.copy()

    def wall_radius(self, z: float) -> float:
        """r(z) for 0 <= z <= depth (mm): R_0 sqrt(1 + (z tan(flare) / R_0)^2), capped at the cavity radius."""
        r0 = self.nostril_radius_mm
        r = r0 * math.sqrt(1.0 + (z * math.tan(math.radians(self.flare_deg)) / r0) ** 2)
        return min(r, self.cavity_radius_mm)

    def local(self, p_world: np.ndarray) -> tuple[float, float]:
        """(z, rho): depth along the axis and distance from it."""
        d = np.asarray(p_world, float) - np.asarray(self.centre_mm, float)
        z = float(d @ self._n)
        rho = float(np.linalg.norm(d - z * self._n))
        return z, rho

    def penetration(self, p_world: np.ndarray, radius_mm: float = 0.0) -> tuple[float, np.ndarray]:
        """How deep a sphere of ``radius_mm`` at p has pushed into tissue (mm), and the push-back direction.

        Zero depth with a zero vector when it touches nothing.
        """
        p = np.asarray(p_world, float)
        z, rho = self.local(p)
        d = p - np.asarray(self.centre_mm, float)
        radial = d - z * self._n
        radial_dir = radial / rho if rho > 1e-9 else self._u
        if z < -radius_mm:
            return 0.0, np.zeros(3)  # in front of the face
        if z < 0.0:
            # touching the face plane outside the nostril hole
            if rho - radius_mm > self.nostril_radius_mm:
                return float(z + radius_mm), -self._n
            return self._rim_contact(z, rho, radius_mm, radial_dir)
        if z > self.depth_mm:
            return float(z - self.depth_mm + radius_mm), -self._n
        depth = rho + radius_mm - self.wall_radius(z)
        if depth <= 0:
            return self._rim_contact(z, rho, radius_mm, radial_dir)
        return float(depth), -radial_dir

    def _rim_contact(self, z: float, rho: float, radius: float, radial_dir: np.ndarray) -> tuple[float, np.ndarray]:
        # the nostril rim is a circle of radius R_0 in the face plane: a sphere may touch its edge
        dz, dr = z, rho - self.nostril_radius_mm
        dist = math.hypot(dz, dr)
        if dist >= radius or (dr < 0 and z >= 0):
            return 0.0, np.zeros(3)
        direction = (dz * self._n + dr * radial_dir) / dist if dist > 1e-9 else -radial_dir
        return float(radius - dist), -direction

    def rim_points(self, count: int = 12, rng: np.random.Generator | None = None, noise_mm: float = 0.0) -> np.ndarray:
        """Key points around the nostril rim (the surgeon's pointer collection for eq. 1)."""
        rng = rng or np.random.default_rng(0)
        ang = np.linspace(0, 2 * np.pi, count, endpoint=False) + rng.uniform(0, 0.2, count)
        c = np.asarray(self.centre_mm, float)
        pts = c + self.nostril_radius_mm * (np.outer(np.cos(ang), self._u) + np.outer(np.sin(ang), self._v))
        return pts + rng.normal(0, noise_mm, pts.shape) if noise_mm else pts
