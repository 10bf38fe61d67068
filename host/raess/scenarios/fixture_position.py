"""The ``fixture-position`` scenario (paper 1 Fig. 9): the scope driven radially outward through the
hyperboloid's buffer layer; its measured speed against the binding constraint's ratio k.

After the usual preparation (registration, nostril fit), the robot goes to a point on the fixture axis
``PROBE_HEIGHT_MM`` in front of the nostril, then is sent towards a point far outside the hyperboloid at
the same height. The approach law asks for more than the fixtures allow all the way, so the speed the
robot actually reaches is the allowed speed: V_0 up to k_1, the speed law between k_1 and k_2, V_lim and
no further outward motion beyond k_2. Evaluated on the robot's own record (world.csv).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from raess.config import load_config
from raess.fixtures.speed_laws import SpeedLaw
from raess.tracking.approach import ApproachLaw, approach_velocity

PROBE_HEIGHT_MM = -20.0  # in front of the nostril plane (negative: outside the nose)
FAR_MM = 30.0  # the outward goal, far beyond R(z)


@dataclass
class ProbePolicy:
    """A target schedule instead of the instrument: the fixture axis point first, then far outward."""

    axis_point_mm: np.ndarray
    outward_mm: np.ndarray
    period_s: float
    law: ApproachLaw
    phase: str = "centre"

    def target(self, instrument_mm: np.ndarray, instrument_axis: np.ndarray, tip_mm: np.ndarray) -> np.ndarray:
        del instrument_mm, instrument_axis
        if self.phase == "centre" and np.linalg.norm(tip_mm - self.axis_point_mm) < 0.3:
            self.phase = "outward"
        return self.axis_point_mm if self.phase == "centre" else self.axis_point_mm + FAR_MM * self.outward_mm

    def velocity(self, error_mm: np.ndarray, allowed_mm_s: float) -> np.ndarray:
        return approach_velocity(error_mm, self.period_s, allowed_mm_s, self.law)


def probe_policy(circle_centre: np.ndarray, normal: np.ndarray, period_s: float, v0: float) -> ProbePolicy:
    side = np.cross(normal, [0.0, 1.0, 0.0] if abs(normal[1]) < 0.9 else [1.0, 0.0, 0.0])
    return ProbePolicy(circle_centre + PROBE_HEIGHT_MM * normal, side / np.linalg.norm(side), period_s,
                       ApproachLaw(time_constant_s=0.05, v_max_mm_s=v0))  # fmt: skip


def make_fixture_position_report(session: Path, out: Path) -> dict[str, Any]:
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = load_config()
    fx = cfg["fixture"]
    events = [json.loads(x) for x in (session / "events.jsonl").read_text().splitlines() if x.strip()]
    nostril = next(e for e in events if e.get("kind") == "nostril")
    c, n, r0 = np.array(nostril["centre_mm"]), np.array(nostril["normal"]), float(nostril["radius_mm"])
    tan_t = math.tan(math.radians(fx["asymptote_deg"]))
    # the robot's own record, on the controller's clock (the world loop's nominal clock stretches under load)
    with open(session / "world" / "robot" / "ur5_truth.csv") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    tip = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows]) * 1000.0
    d = tip - c
    z = d @ n
    radial = np.linalg.norm(d - np.outer(z, n), axis=1)
    k_pos = radial / np.hypot(r0, z * tan_t)
    # the scope keeps its (vertical, along the normal) orientation here, so its axis line meets the base
    # plane at the tip's radial offset: the axis-line ratio is d_0 / R_0 = radial / R_0 (Table 1). With the
    # same k_1 / k_2, the allowed speed is the law at the larger of the two ratios (the minimum speed wins).
    k_axis = radial / r0
    k = np.maximum(k_pos, k_axis)
    # the robot's 0.1 mm repeatability noise differentiated at the servo rate is large: smooth first
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(t)))
    speed = np.linalg.norm(savgol_filter(tip, 9, 2, deriv=1, delta=dt, axis=0), axis=1)
    # the following window: the world's pedal events, mapped to the robot's clock through world.csv
    from raess.scenarios.report import _events, _follow_windows, bringup_done_mono

    with open(session / "world" / "world.csv") as f:
        wrows = list(csv.DictReader(f))
    wt = np.array([float(r["t"]) for r in wrows])
    rt = np.array([float(r["robot_t"]) for r in wrows])
    following = np.zeros(len(t), bool)
    for a, b in _follow_windows(_events(session / "world" / "world_events.jsonl"), bringup_done_mono(session)):
        ra, rb = np.interp([a, min(b, wt[-1])], wt, rt)
        following |= (t >= ra) & (t <= rb)
    sel = following & (np.abs(z - PROBE_HEIGHT_MM) < 1.0) & (np.gradient(radial, t) > 0.05)
    law = SpeedLaw(fx["speed_law"], fx["v0_mm_s"], fx["vlim_mm_s"])
    k1, k2 = fx["position"]["k1"], fx["position"]["k2"]
    expected = np.array([law(float(ki), k1, k2) for ki in k[sel]])
    err = speed[sel] - expected
    summary = {"scenario": "fixture-position", "session": str(session), "samples": int(sel.sum()),
               "max_k": float(k[following].max()) if following.any() else None,
               "speed_vs_law_mean_abs_mm_s": float(np.mean(np.abs(err))) if sel.any() else None,
               "binding": "axis_line" if bool(sel.any() and np.mean(k_axis[sel] >= k_pos[sel]) > 0.5) else "position",
               "k1": k1, "k2": k2, "v0_mm_s": fx["v0_mm_s"], "vlim_mm_s": fx["vlim_mm_s"],
               "paper": "paper 1 Fig. 9: speed falls from V_0 to V_lim across the buffer layer"}  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    kk = np.linspace(0, 1.3, 200)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(k[sel], speed[sel], ".", ms=2, label="measured TCP speed (robot record)")
    ax.plot(kk, [law(float(x), k1, k2) for x in kk], "-", label=f"{fx['speed_law']} law (eq. 2/3)")
    ax.axvline(k1, ls="--", c="grey", lw=0.8)
    ax.axvline(k2, ls="--", c="grey", lw=0.8)
    ax.set_xlabel("binding ratio k = max(r / R(z), d_0 / R_0)")
    ax.set_ylabel("speed (mm/s)")
    ax.legend()
    ax.set_title("Position constraint: speed across the buffer layer (paper 1 Fig. 9)")
    fig.tight_layout()
    fig.savefig(out / "speed_vs_k.png", dpi=110)
    plt.close(fig)
    if summary["samples"]:
        text = (f"max k reached {summary['max_k']:.3f} (k2 = {k2}); mean |speed - law| "
                f"{summary['speed_vs_law_mean_abs_mm_s']:.2f} mm/s over {summary['samples']} samples.")  # fmt: skip
    else:
        text = "no outward motion was recorded while the pedal was held (see the session's commands.jsonl)."
    (out / "README.md").write_text(f"# Report: fixture-position\n\n{text}\n\n![speed vs k](speed_vs_k.png)\n")
    return summary
