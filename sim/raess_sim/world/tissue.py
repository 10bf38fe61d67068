"""Tissue contact force on the endoscope tip, and the force sensor's ADC counts.

A Kelvin-Voigt contact (spring and damper, the usual soft-tissue indentation model at these scales):
F = k d + c d_dot along the push-back direction, zero without contact, never pulling. Stiffness per tissue
is our choice (the paper gives forces, not stiffness): k is set so that the tissue's maximum contact force
of paper 1 Table 2 (eps_H) is reached at ``depth_at_eps_h_mm`` of indentation (2 mm by default, nasal
mucosa being soft and thin over bone).

The sensor amplifier maps each axis to the firmware's ADC: 512 counts = 0 N, ±511 counts = ±full scale
(``firmware.force.adc_full_scale_n`` in the configuration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TissueContact:
    eps_high_n: float
    depth_at_eps_h_mm: float = 2.0
    damping_ns_per_mm: float = 0.02
    _last_depth: float = 0.0

    @property
    def stiffness_n_per_mm(self) -> float:
        return self.eps_high_n / self.depth_at_eps_h_mm

    def force(self, depth_mm: float, direction: np.ndarray, dt: float) -> np.ndarray:
        """Force vector (N) on the tip for indentation ``depth_mm`` along ``direction`` (unit, push-back)."""
        rate = (depth_mm - self._last_depth) / dt if dt > 0 else 0.0
        self._last_depth = depth_mm
        if depth_mm <= 0:
            return np.zeros(3)
        magnitude = max(0.0, self.stiffness_n_per_mm * depth_mm + self.damping_ns_per_mm * rate)
        return magnitude * np.asarray(direction, float)


def force_to_adc(force_n: np.ndarray, full_scale_n: float) -> tuple[int, int, int]:
    """Three ADC counts (0..1023) for a force vector; saturates at the rails like the real amplifier."""
    counts = np.clip(np.round(512 + np.asarray(force_n, float) / full_scale_n * 511), 0, 1023).astype(int)
    return int(counts[0]), int(counts[1]), int(counts[2])


def adc_to_force(counts: tuple[int, int, int], full_scale_n: float) -> np.ndarray:
    return (np.asarray(counts, float) - 512) / 511 * full_scale_n
