"""The ``fixture-orientation`` scenario (paper 1 Fig. 8): the endoscope tilted beyond the hyperboloid's
asymptote angle theta; its angle phi to the fixture axis against theta * k_1 / theta * k_2, and its angular
speed against the allowed one.

After the usual preparation the tip goes to ``PROBE_DEPTH_MM`` in front of the nostril centre, on the fixture
axis, looking along it; then the commanded axis is turned towards ``TILT_FACTOR * theta`` about a side
direction, the tip held. The approach law asks for more than the fixtures allow all the way, so the angular
speed the robot reaches is the allowed one (docs/paper-notes.md F5): Omega_0 = V_0 / L up to theta * k_1,
falling by the speed law to Omega_lim = V_lim / L at theta * k_2, and no further tilt beyond. So close to
the nostril the axis line stays near its centre (the axis-line constraint stays safe up to
``atan(k_1 R_0 / depth)``) and the orientation constraint is the binding one.

Evaluated on the world's ground truth of the robot (its own record, ``world/robot/ur5_truth.csv``) against
the true nasal axis (``world/scene_truth.json``).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from raess.config import load_config
from raess.fixtures.speed_laws import SpeedLaw
from raess.geometry import rotvec_to_matrix
from raess.tracking.approach import ApproachLaw, approach_velocity

PROBE_DEPTH_MM = 5.0  # the tip this far in front of the nostril centre, on the axis
TILT_FACTOR = 1.6  # the commanded tilt, in units of theta (beyond k_2: the fixture must stop it)
PHI_TOLERANCE_DEG = 1.0  # phi may exceed theta * k_2 by this much (servo lag, registration of the axis)
SPEED_TOLERANCE_RAD_S = 0.01  # the measured angular speed may exceed the allowed one by this much (noise)


@dataclass
class OrientationProbe:
    """Tip held on the fixture axis; the axis first along it, then commanded beyond theta."""

    tip_mm: np.ndarray
    normal: np.ndarray
    tilt_axis: np.ndarray
    tilt_rad: float
    period_s: float
    law: ApproachLaw
    phase: str = "centre"

    def target(self, instrument_mm: np.ndarray, instrument_axis: np.ndarray, tip_mm: np.ndarray) -> np.ndarray:
        del instrument_mm, instrument_axis
        if self.phase == "centre" and np.linalg.norm(tip_mm - self.tip_mm) < 0.3:
            self.phase = "tilt"
        return self.tip_mm

    def target_axis(self) -> np.ndarray:
        if self.phase == "centre":
            return self.normal
        return rotvec_to_matrix(self.tilt_axis * self.tilt_rad) @ self.normal

    def velocity(self, error_mm: np.ndarray, allowed_mm_s: float) -> np.ndarray:
        return approach_velocity(error_mm, self.period_s, allowed_mm_s, self.law)


def _side(normal: np.ndarray) -> np.ndarray:
    side = np.cross(normal, [0.0, 1.0, 0.0] if abs(normal[1]) < 0.9 else [1.0, 0.0, 0.0])
    return side / np.linalg.norm(side)


def orientation_probe(centre: np.ndarray, normal: np.ndarray, period_s: float, cfg: Any) -> OrientationProbe:
    theta = math.radians(cfg["fixture"]["asymptote_deg"])
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    centre = np.asarray(centre, float)
    law = ApproachLaw(time_constant_s=0.05, v_max_mm_s=cfg["fixture"]["v0_mm_s"])
    return OrientationProbe(centre - PROBE_DEPTH_MM * n, n, _side(n), TILT_FACTOR * theta, period_s, law)


def ground_truth_angles(session: Path) -> dict[str, np.ndarray]:
    """From the robot's own record: time, phi (rad) to the true nasal axis, and the axis' angular speed."""
    from scipy.signal import savgol_filter

    scene = json.loads((session / "world" / "scene_truth.json").read_text())
    n = np.asarray(scene["nasal_axis"], float)
    n /= np.linalg.norm(n)
    with open(session / "world" / "robot" / "ur5_truth.csv") as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    axes = np.array([rotvec_to_matrix(np.array([float(r["rx"]), float(r["ry"]), float(r["rz"])]))[:, 2] for r in rows])
    phi = np.arccos(np.clip(axes @ n, -1.0, 1.0))
    dt = float(np.median(np.diff(t)))
    da = savgol_filter(axes, 9, 2, deriv=1, delta=dt, axis=0)
    return {"t": t, "phi": phi, "omega": np.linalg.norm(da, axis=1)}


def _following(session: Path, t: np.ndarray) -> np.ndarray:
    from raess.scenarios.report import _events, _follow_windows, bringup_done_mono

    with open(session / "world" / "world.csv") as f:
        wrows = list(csv.DictReader(f))
    wt = np.array([float(r["t"]) for r in wrows])
    rt = np.array([float(r["robot_t"]) for r in wrows])
    on = np.zeros(len(t), bool)
    for a, b in _follow_windows(_events(session / "world" / "world_events.jsonl"), bringup_done_mono(session)):
        ra, rb = np.interp([a, min(b, wt[-1])], wt, rt)
        on |= (t >= ra) & (t <= rb)
    return on


def make_fixture_orientation_report(session: Path, out: Path) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = load_config()
    fx = cfg["fixture"]
    theta = math.radians(fx["asymptote_deg"])
    k1, k2 = fx["orientation"]["k1"], fx["orientation"]["k2"]
    lever = float(cfg["endoscope"]["length_mm"])
    law = SpeedLaw(fx["speed_law"], fx["v0_mm_s"], fx["vlim_mm_s"])
    gt = ground_truth_angles(session)
    t, phi, omega = gt["t"], gt["phi"], gt["omega"]
    on = _following(session, t)
    allowed = np.array([law(float(p / theta), k1, k2) / lever for p in phi])
    beyond_k1 = on & (phi > k1 * theta)
    # the axis turning outward (phi increasing) beyond k_1: the part the speed law must hold back
    outward = beyond_k1 & (np.gradient(phi, t) > 0)
    excess = omega[outward] - allowed[outward]
    cmds = [json.loads(x) for x in (session / "commands.jsonl").read_text().splitlines() if x.strip()]
    cmds = [c for c in cmds if c.get("cmd") == "servoL" and "w_rad_s" in c]
    summary = {
        "scenario": "fixture-orientation", "session": str(session),
        "theta_deg": fx["asymptote_deg"], "k1": k1, "k2": k2, "lever_mm": lever,
        "omega0_rad_s": fx["v0_mm_s"] / lever, "omegalim_rad_s": fx["vlim_mm_s"] / lever,
        "max_phi_deg": float(np.degrees(phi[on].max())) if on.any() else None,
        "max_k": float(phi[on].max() / theta) if on.any() else None,
        "phi_tolerance_deg": PHI_TOLERANCE_DEG,
        "samples_beyond_k1_outward": int(outward.sum()),
        "max_omega_excess_rad_s": float(excess.max()) if excess.size else None,
        "speed_tolerance_rad_s": SPEED_TOLERANCE_RAD_S,
        "commanded_max_excess_rad_s": max((float(np.linalg.norm(c["w_rad_s"])) - c["allowed_rad_s"] for c in cmds),
                                          default=None),
        "paper": "paper 1 Fig. 8: the angle between endoscope and normal stays within the outer layer's maximum "
                 "angle (theta = 30 deg, V_lim = 1 mm/s, V_0 = 15/20 mm/s); the speed satisfies the angle constraint",
    }  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    ts = t[on] - t[on][0] if on.any() else t
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(ts, np.degrees(phi[on]), label="phi (robot record)")
    ax[0].axhline(math.degrees(theta * k1), c="g", lw=0.8, label="theta k1 (inner)")
    ax[0].axhline(math.degrees(theta * k2), c="r", ls="--", lw=0.8, label="theta k2 (outer)")
    ax[0].set_ylabel("angle to the axis (deg)")
    ax[0].legend(loc="lower right")
    ax[1].plot(ts, omega[on], lw=0.8, label="measured angular speed")
    ax[1].plot(ts, allowed[on], "k--", lw=0.8, label="allowed (speed law / L)")
    if cmds:
        ct = np.array([c["t"] for c in cmds])
        ax2 = ax[1].twiny()
        ax2.plot(ct - ct[0], [np.linalg.norm(c["w_rad_s"]) for c in cmds], c="orange", lw=0.6, alpha=0.7)
        ax2.set_xticks([])
        ax[1].plot([], [], c="orange", label="commanded (host clock)")
    ax[1].set_ylabel("rad/s")
    ax[1].set_xlabel("time while following (s)")
    ax[1].legend(loc="upper right")
    fig.suptitle("Orientation constraint (paper 1 Fig. 8)")
    fig.tight_layout()
    fig.savefig(out / "orientation.png", dpi=110)
    plt.close(fig)
    text = (f"max phi {summary['max_phi_deg']:.2f} deg (theta k2 = {math.degrees(theta * k2):.1f} deg, "
            f"tolerance {PHI_TOLERANCE_DEG} deg); max angular speed above allowed beyond k1: "
            f"{summary['max_omega_excess_rad_s']} rad/s over {summary['samples_beyond_k1_outward']} "
            "samples.")  # fmt: skip
    (out / "README.md").write_text(f"# Report: fixture-orientation\n\n{text}\n\n![orientation](orientation.png)\n")
    return summary
