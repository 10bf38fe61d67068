"""The instrument tip estimate: 20 Hz tracker positions fused with the IMU's filtered acceleration.

Paper 1 III.B puts an IMU on the instrument "to achieve more accurate acceleration tracking": the tracker
gives positions at ~20 Hz, the firmware's adaptive Kalman filter gives acceleration at 100 Hz. A
constant-acceleration Kalman filter per axis (state [p, v, a] x 3, filterpy's ``KalmanFilter``) takes both
as measurements, so the target moves smoothly between tracker frames instead of jumping every 50 ms, and
the white-jerk process noise makes it a low-pass against tremor and tracker noise.

Frames: positions in the robot base frame (mm, after registration); the IMU measures specific force in its
own frame, mounted in the instrument marker's frame, so world acceleration = R_world_marker f + g.

Outliers: a tracker position farther than ``gate_mm`` (the dead zone's eps_DH) from the prediction is not
fused -- a reflection or a marker swap would otherwise be smeared into a ramp of steps each below eps_DH,
and followed (measured: a 40 mm, 0.3 s jump moved the scope 5.7 mm). After ``release_frames`` such frames
in a row the jump is real (the instrument was moved or re-inserted): the filter restarts there, and the
dead zone sees the whole jump and holds (paper 1 Sec. III.B, eps_DH).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from filterpy.kalman import KalmanFilter

from raess.geometry import norm3

G_MM_S2 = np.array([0.0, 0.0, -9806.65])  # gravity in the robot base frame (z up)


def _blocks(one: np.ndarray) -> np.ndarray:
    """The same 3x3 per-axis block for x, y, z: state order [px, vx, ax, py, vy, ay, pz, vz, az]."""
    return np.kron(np.eye(3), one)


@dataclass
class InstrumentEstimate:
    tracker_noise_mm: float = 0.25 / np.sqrt(3)  # per axis (0.25 mm RMS 3-D)
    accel_noise_mm_s2: float = 50.0
    jerk_psd: float = 2.0e5  # (mm/s^3)^2 / Hz: how fast the hand may change its acceleration
    kf: KalmanFilter = field(init=False, repr=False)
    gate_mm: float = 30.0  # eps_DH: a position this far from the prediction is an outlier
    release_frames: int = 3  # ... unless this many come in a row: then it is where the instrument is
    t: float | None = None
    rejected: int = 0  # tracker positions not fused (outliers), in all
    _initialised: bool = False
    _run: int = 0  # consecutive outliers

    def __post_init__(self) -> None:
        self.kf = KalmanFilter(dim_x=9, dim_z=3)
        self.kf.P = _blocks(np.diag([100.0, 1e4, 1e6]))
        self._h_pos = _blocks(np.array([[1.0, 0.0, 0.0]]))
        self._h_acc = _blocks(np.array([[0.0, 0.0, 1.0]]))
        self._r_pos = np.eye(3) * self.tracker_noise_mm**2
        self._r_acc = np.eye(3) * self.accel_noise_mm_s2**2

    def _predict_to(self, t: float) -> None:
        if self.t is None:
            self.t = t
            return
        dt = t - self.t
        if dt <= 0:
            return
        f1 = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        q1 = self.jerk_psd * np.array(
            [[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2], [dt**3 / 6, dt**2 / 2, dt]]
        )
        self.kf.F, self.kf.Q = _blocks(f1), _blocks(q1)
        self.kf.predict()
        self.t = t

    def add_position(self, t: float, p_mm: np.ndarray) -> None:
        """A tracker position of the instrument tip (robot frame, mm) measured at time t (s)."""
        p = np.asarray(p_mm, float).reshape(3)
        if self._initialised and norm3(p - self.position(t)) > self.gate_mm:
            self._run += 1
            if self._run < self.release_frames:
                self.rejected += 1
                return
            self._initialised = False  # released: a real jump, restart where the instrument now is
        self._run = 0
        if not self._initialised:
            self.kf.x = np.zeros((9, 1))
            self.kf.x[0::3, 0] = p
            self.kf.P = _blocks(np.diag([100.0, 1e4, 1e6]))
            self._initialised, self.t = True, t
            return
        self._predict_to(t)
        self.kf.update(p.reshape(3, 1), R=self._r_pos, H=self._h_pos)

    def add_acceleration(self, t: float, f_sensor_m_s2: np.ndarray, rot_world_sensor: np.ndarray) -> None:
        """An IMU specific force (m/s^2, sensor frame) at time t, with the sensor's orientation in the world."""
        if not self._initialised:
            return
        a_world = rot_world_sensor @ (np.asarray(f_sensor_m_s2, float) * 1000.0) + G_MM_S2
        self._predict_to(t)
        self.kf.update(a_world.reshape(3, 1), R=self._r_acc, H=self._h_acc)

    def position(self, t: float | None = None) -> np.ndarray:
        """The estimate at time t (extrapolated from the last measurement without changing the filter)."""
        x = self.kf.x[:, 0]
        p, v, a = x[0::3], x[1::3], x[2::3]
        if t is None or self.t is None:
            return p.copy()
        dt = max(0.0, t - self.t)
        return p + v * dt + a * dt * dt / 2

    def velocity(self, t: float | None = None) -> np.ndarray:
        """The velocity estimate (mm/s) at time t (extrapolated with the estimated acceleration)."""
        x = self.kf.x[:, 0]
        v, a = x[1::3], x[2::3]
        if t is None or self.t is None:
            return v.copy()
        return v + a * max(0.0, t - self.t)

    @property
    def ready(self) -> bool:
        return self._initialised
