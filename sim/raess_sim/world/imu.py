"""MPU-6050-class IMU on the instrument: acceleration and angular rate into its register file.

Registers 0x3B..0x48 (ACCEL_XOUT_H .. GYRO_ZOUT_L, big-endian int16), full scale ±4 g (8192 LSB/g) and
±500 °/s (65.5 LSB per °/s) — the ranges the firmware configures at setup (ACCEL_CONFIG = 0x08,
GYRO_CONFIG = 0x08). White noise and occasional spikes (the "impurity mutation information" paper 1's
Fig. 5 filter removes) are added here, so the firmware's filter has something real to do.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

G = 9.80665
ACCEL_LSB_PER_G = 8192.0
GYRO_LSB_PER_DPS = 65.5
TEMP_OFFSET = -521  # register value at 35 °C (datasheet: T = reg / 340 + 36.53)


@dataclass
class ImuModel:
    accel_noise_ms2: float = 0.02
    gyro_noise_rads: float = 0.002
    spike_probability: float = 0.002
    spike_ms2: float = 8.0
    seed: int = 3
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def measure(self, accel_world_ms2: np.ndarray, rot_world_from_sensor: np.ndarray, omega_sensor: np.ndarray):
        """Specific force (accel - gravity) and angular rate in the sensor frame, with noise and spikes."""
        f_world = np.asarray(accel_world_ms2, float) + np.array([0.0, 0.0, G])  # at rest: +1 g up
        f = rot_world_from_sensor.T @ f_world + self._rng.normal(0, self.accel_noise_ms2, 3)
        if self._rng.random() < self.spike_probability:
            f[self._rng.integers(0, 3)] += self._rng.choice([-1, 1]) * self.spike_ms2
        w = np.asarray(omega_sensor, float) + self._rng.normal(0, self.gyro_noise_rads, 3)
        return f, w

    @staticmethod
    def registers(f_sensor_ms2: np.ndarray, omega_sensor_rads: np.ndarray) -> bytes:
        """The 14 bytes 0x3B..0x48 for a specific force (m/s^2) and angular rate (rad/s)."""
        acc = np.clip(np.round(np.asarray(f_sensor_ms2) / G * ACCEL_LSB_PER_G), -32768, 32767).astype(int)
        gyr = np.clip(np.round(np.degrees(omega_sensor_rads) * GYRO_LSB_PER_DPS), -32768, 32767).astype(int)
        return struct.pack(">hhhhhhh", *acc, TEMP_OFFSET, *gyr)
