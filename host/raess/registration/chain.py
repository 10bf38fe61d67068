"""The tracker-to-robot transform chain (paper 1 eq. 11): reference, endoscope and instrument markers.

Paper 1 eq. 11 (as printed): ``T_URtoNDI = T_N1 . T_NtoR`` and
``T_tracking = T_N2 . T_URtoNDI^-1 = T_N2 . T_NtoR^-1 . T_N1^-1``. The left-to-right order is that of a
row-vector convention; docs/paper-notes.md records our reading. With ``T_a_b`` mapping frame ``b`` into ``a``
(column vectors) and frames B (robot base), N (NDI camera), F (reference marker, "Optical target1"),
E (endoscope marker), I (instrument marker, "Optical target2"):

    T_B_I = T_B_F . inv(T_N_F) . T_N_I

``T_B_F`` is the paired-point registration (eqs. 4-10) done in reference-marker coordinates, so the camera
may move after registration; only the reference marker must stay fixed to the robot base. Without a
reference marker pass ``T_N_F = I`` (the registration is then NDI -> robot and the camera must not move).
The endoscope marker is tied to the robot TCP by the hand-eye calibration ``T_TCP_E``
(:mod:`raess.registration.hand_eye`), which gives an independent check of the chain at every sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raess.registration.transforms import check_transform, invert, pose_difference


@dataclass(frozen=True)
class TrackerChain:
    """``T_base_ref``: registration result (reference-marker -> robot base); ``T_tcp_scope_marker``: hand-eye."""

    T_base_ref: np.ndarray
    T_tcp_scope_marker: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_transform(self.T_base_ref, "T_base_ref")
        if self.T_tcp_scope_marker is not None:
            check_transform(self.T_tcp_scope_marker, "T_tcp_scope_marker")

    def in_base(self, T_ndi_ref: np.ndarray, T_ndi_marker: np.ndarray) -> np.ndarray:
        """Pose of any tracked marker in the robot base frame (paper 1 eq. 11)."""
        F = check_transform(T_ndi_ref, "T_ndi_ref (reference marker pose)")
        M = check_transform(T_ndi_marker, "T_ndi_marker (tracked marker pose)")
        return self.T_base_ref @ invert(F) @ M

    def instrument_in_base(self, T_ndi_ref: np.ndarray, T_ndi_instrument: np.ndarray) -> np.ndarray:
        """T_tracking of eq. 11: the instrument marker in the robot base frame."""
        return self.in_base(T_ndi_ref, T_ndi_instrument)

    def tcp_from_tracker(self, T_ndi_ref: np.ndarray, T_ndi_scope_marker: np.ndarray) -> np.ndarray:
        """The robot TCP pose as the tracker sees it (needs the hand-eye calibration)."""
        if self.T_tcp_scope_marker is None:
            raise ValueError("tcp_from_tracker: no marker-to-TCP (hand-eye) calibration in this chain")
        return self.in_base(T_ndi_ref, T_ndi_scope_marker) @ invert(self.T_tcp_scope_marker)

    def tcp_disagreement(
        self, T_base_tcp_robot: np.ndarray, T_ndi_ref: np.ndarray, T_ndi_scope_marker: np.ndarray
    ) -> tuple[float, float]:
        """(mm, deg) between the TCP pose the robot reports and the one the tracker chain gives."""
        return pose_difference(
            check_transform(T_base_tcp_robot, "T_base_tcp_robot"), self.tcp_from_tracker(T_ndi_ref, T_ndi_scope_marker)
        )


def tool_tip_and_axis(
    T_base_marker: np.ndarray, tip_in_marker_mm: np.ndarray, axis_in_marker: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A tool's tip point and unit shaft axis (towards the tip) in the base frame, from its marker pose."""
    T = check_transform(T_base_marker, "T_base_marker")
    a = np.asarray(axis_in_marker, float).reshape(3)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"axis_in_marker must be a non-zero vector, got {a.tolist()}")
    tip = T[:3, :3] @ np.asarray(tip_in_marker_mm, float).reshape(3) + T[:3, 3]
    return tip, T[:3, :3] @ (a / n)
