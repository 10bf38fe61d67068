"""Planning defaults from the one configuration: ``[planning]``, the endoscope's diameter, the fixture's V_0.

An unreadable or invalid configuration is an error (raess.config.ConfigError naming the key), never a
silent fallback.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class PlanningDefaults:
    threshold_hu: float
    scope_diameter_mm: float
    clearance_cost_weight: float
    clearance_cost_margin_mm: float
    ct_fixture_buffer_mm: float
    ct_fixture_v0_mm_s: float
    view_angle_deg: float

    @classmethod
    def load(cls, config: Any = None) -> PlanningDefaults:
        if config is None:
            from raess.config import load_config

            config = load_config()
        p = config["planning"]
        return cls(
            threshold_hu=float(p["threshold_hu"]),
            scope_diameter_mm=float(config["endoscope"]["diameter_mm"]),
            clearance_cost_weight=float(p["clearance_cost_weight"]),
            clearance_cost_margin_mm=float(p["clearance_cost_margin_mm"]),
            ct_fixture_buffer_mm=float(p["ct_fixture_buffer_mm"]),
            ct_fixture_v0_mm_s=float(config["fixture"]["v0_mm_s"]),
            view_angle_deg=float(config["endoscope"]["view_angle_deg"]),
        )
