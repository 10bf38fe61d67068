"""The world's state and its step: hand, phantom, tissue force, IMU, pedals -> the firmware's inputs.

:class:`World` owns no servers (the runner in :mod:`raess_sim.world.runner` does); it turns the robot's
TCP pose and the time into the sim-I/O INPUTS image, answers the NDI simulator's pose queries, applies
operator and fault-injection commands, and records ground truth as it goes.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raess_sim.simio import Inputs
from raess_sim.world.hand import HandTrajectory, Tremor, Waypoint
from raess_sim.world.imu import ImuModel
from raess_sim.world.pedals import BouncingSwitch
from raess_sim.world.phantom import NasalPhantom
from raess_sim.world.scenarios import SCENARIOS
from raess_sim.world.scene import Scene, transform
from raess_sim.world.tissue import TissueContact, force_to_adc

PIN_LEFT, PIN_RIGHT = 2, 3


@dataclass
class WorldOptions:
    scenario: str = "idle"
    scope_radius_mm: float = 2.0  # 4 mm rigid sinus endoscope
    eps_high_n: float = 3.5628  # stiffness reference: the active tissue's eps_H (config default profile)
    depth_at_eps_high_mm: float = 2.0
    adc_full_scale_n: float = 40.0
    pedal_bounce_ms: float = 3.0
    seed: int = 1
    record_hz: float = 200.0


@dataclass
class World:
    scene: Scene
    phantom: NasalPhantom
    options: WorldOptions = field(default_factory=WorldOptions)
    record_dir: Path | None = None

    def __post_init__(self) -> None:
        o = self.options
        self._lock = threading.Lock()
        self.hand = SCENARIOS[o.scenario](self.scene.nostril_mm, self.scene.nasal_axis, o.seed)
        self._hand_t0 = 0.0
        self.tissue = TissueContact(o.eps_high_n, o.depth_at_eps_high_mm)
        self.imu = ImuModel(seed=o.seed)
        self.left = BouncingSwitch(o.pedal_bounce_ms, seed=o.seed)
        self.right = BouncingSwitch(o.pedal_bounce_ms, seed=o.seed + 1)
        self.t = 0.0
        # the instrument's orientation (shaft along the nasal axis); its IMU is mounted in this frame
        n = self.scene.nasal_axis
        x = np.cross([0.0, 1.0, 0.0], n)
        x = x / np.linalg.norm(x)
        self.instrument_rot = np.column_stack([x, np.cross(n, x), n])
        self.instrument_mm = np.zeros(3)
        self.tip_mm = np.zeros(3)
        self.force_n = np.zeros(3)  # on the endoscope tip, world frame
        self.extra_force_n: np.ndarray | None = None  # fault injection, sensor frame
        self.occluded_until: dict[str, float] = {}
        self.outlier: tuple[str, np.ndarray, float] | None = None  # fault injection: (tool, offset mm, until t)
        self.permit = False
        self.tcp = np.eye(4)
        self._next_record = 0.0
        self._gt = None
        if self.record_dir is not None:
            self.record_dir.mkdir(parents=True, exist_ok=True)
            self._gt = open(self.record_dir / "world.csv", "a", buffering=1)  # noqa: SIM115
            self._gt.write("t,instr_x,instr_y,instr_z,tip_x,tip_y,tip_z,fx,fy,fz,f_mag,permit,left,right,robot_t\n")
            self._events = open(self.record_dir / "world_events.jsonl", "a", buffering=1)  # noqa: SIM115

    # ---- commands (operator, scenario, fault injection) ---------------------------------------------
    def event(self, kind: str, **fields: object) -> None:
        if self._gt is not None:
            import json

            # world time, and the machine's monotonic clock: the host's session logs carry the same clock
            rec = {"t": self.t, "mono": round(time.monotonic(), 6), "kind": kind, **fields}
            self._events.write(json.dumps(rec) + "\n")

    def set_pedal(self, which: str, pressed: bool) -> None:
        sw = {"left": self.left, "right": self.right}.get(which)
        if sw is None:
            raise ValueError(f"pedal {which!r}: 'left' or 'right'")
        with self._lock:
            sw.set(pressed, self.t)
        self.event("pedal", which=which, pressed=pressed)

    def chatter_pedal(self, which: str, seconds: float, max_gap_ms: float) -> None:
        sw = {"left": self.left, "right": self.right}.get(which)
        if sw is None:
            raise ValueError(f"pedal {which!r}: 'left' or 'right'")
        with self._lock:
            sw.chatter(self.t, seconds, max_gap_ms)
        self.event("pedal_chatter", which=which, seconds=seconds, max_gap_ms=max_gap_ms)

    def set_extra_force(self, newtons: list[float] | None) -> None:
        if newtons is not None and (np.shape(newtons) != (3,) or not np.all(np.isfinite(np.asarray(newtons, float)))):
            raise ValueError(f"force: newtons must be three finite numbers (x, y, z) or null, got {newtons!r}")
        with self._lock:
            self.extra_force_n = None if newtons is None else np.asarray(newtons, float).reshape(3)
        self.event("extra_force", newtons=newtons)

    def occlude(self, tool: str, seconds: float) -> None:
        with self._lock:
            self.occluded_until[tool] = self.t + seconds
        self.event("occlude", tool=tool, seconds=seconds)

    def jump(self, tool: str, mm: list[float], seconds: float) -> None:
        """Fault injection: the tracker reports ``tool`` displaced by ``mm`` (camera-independent, world frame)
        for ``seconds`` -- a reflection or a marker swap, not a real motion (the tracker outlier fault)."""
        offset = np.asarray(mm, float).reshape(3)
        with self._lock:
            self.outlier = (tool, offset, self.t + float(seconds))
        self.event("outlier", tool=tool, mm=offset.tolist(), seconds=float(seconds))

    def set_scenario(self, name: str) -> None:
        if name not in SCENARIOS:
            raise ValueError(f"scenario {name!r}: one of {sorted(SCENARIOS)}")
        with self._lock:
            self.hand = SCENARIOS[name](self.scene.nostril_mm, self.scene.nasal_axis, self.options.seed)
            self._hand_t0 = self.t
        self.event("scenario", name=name)

    def point_at(self, mm: list[float] | None, seconds: float = 0.6) -> None:
        """The simulated surgeon puts the tracked instrument's tip on a world point (e.g. a CT fiducial) and
        holds it there, with a light tremor; None: back to the idle hand (the CT registration's touches)."""
        with self._lock:
            if mm is None:
                self.hand = SCENARIOS["idle"](self.scene.nostril_mm, self.scene.nasal_axis, self.options.seed)
            else:
                here = tuple(float(v) for v in self.instrument_mm)
                goal = tuple(float(v) for v in np.asarray(mm, float).reshape(3))
                self.hand = HandTrajectory([Waypoint(0.0, here), Waypoint(float(seconds), goal)],
                                           Tremor(0.1, seed=self.options.seed))  # fmt: skip
            self._hand_t0 = self.t
        self.event("point", mm=mm)

    # ---- the step ------------------------------------------------------------------------------------
    def step(self, t: float, tcp_pose_m: np.ndarray, dt: float = 0.001, robot_t: float = float("nan")) -> Inputs:
        """Advance to time t (s) with the robot at ``tcp_pose_m``; returns the firmware's input image.

        ``robot_t`` (the robot controller's clock at that pose) is recorded so reports can align the world's
        events with the robot's own record."""
        with self._lock:
            self.t = t
            self.tcp = self.scene.tcp_matrix(tcp_pose_m)
            p, _v, a = self.hand.sample(t - self._hand_t0)
            self.instrument_mm = p
            self.tip_mm = self.tcp[:3, 3]
            depth, direction = self.phantom.penetration(self.tip_mm, self.options.scope_radius_mm)
            self.force_n = self.tissue.force(depth, direction, dt)
            r_tcp = self.tcp[:3, :3]
            f_sensor = r_tcp.T @ self.force_n
            if self.extra_force_n is not None:
                f_sensor = f_sensor + self.extra_force_n
            adc = force_to_adc(f_sensor, self.options.adc_full_scale_n)
            f_imu, w_imu = self.imu.measure(a / 1000.0, self.instrument_rot, np.zeros(3))
            din = (self.left.level_at(t) << PIN_LEFT) | (self.right.level_at(t) << PIN_RIGHT)
            inputs = Inputs(int(t * 1000), (*adc, 0, 0, 0), din, ImuModel.registers(f_imu, w_imu))
            if self._gt is not None and t >= self._next_record:
                self._next_record = t + 1.0 / self.options.record_hz
                f = f_sensor
                self._gt.write(
                    f"{t:.4f},{p[0]:.3f},{p[1]:.3f},{p[2]:.3f},{self.tip_mm[0]:.3f},{self.tip_mm[1]:.3f},"
                    f"{self.tip_mm[2]:.3f},{f[0]:.4f},{f[1]:.4f},{f[2]:.4f},{np.linalg.norm(f):.4f},"
                    f"{int(self.permit)},{int(self.left.pressed_at(t))},{int(self.right.pressed_at(t))},{robot_t:.4f}\n"
                )
            return inputs

    def set_permit(self, permit: bool, why: str = "") -> None:
        if permit != self.permit:
            self.event("permit", value=permit, **({"why": why} if why and not permit else {}))
        self.permit = permit

    # ---- the tracker's view --------------------------------------------------------------------------
    def pose_source(self, tool: str, t: float) -> np.ndarray | None:
        """Truth for the NDI simulator, in camera coordinates (mm); None while a tool is hidden."""
        del t  # the world's latest state is the truth now
        with self._lock:
            if self.occluded_until.get(tool, -1.0) > self.t:
                return None
            if tool == "instrument":
                world = transform(self.instrument_rot, self.instrument_mm)
            elif tool == "endoscope":
                world = self.tcp @ self.scene.endoscope_marker_in_tcp
            elif tool == "reference":
                world = self.scene.reference_pose()
            else:
                return None
            if self.outlier is not None and self.outlier[0] == tool and self.outlier[2] > self.t:
                world = world.copy()
                world[:3, 3] += self.outlier[1]
            return self.scene.to_camera(world)

    def status(self) -> dict[str, object]:
        with self._lock:
            return {
                "t": self.t,
                "instrument_mm": self.instrument_mm.round(3).tolist(),
                "tip_mm": self.tip_mm.round(3).tolist(),
                "force_n": self.force_n.round(4).tolist(),
                "permit": self.permit,
                "left": self.left.pressed_at(self.t),
                "right": self.right.pressed_at(self.t),
            }

    def close(self) -> None:
        if self._gt is not None:
            self._gt.close()
            self._events.close()
            self._gt = None
