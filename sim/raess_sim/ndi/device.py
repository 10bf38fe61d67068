"""The simulated NDI Polaris position sensor: tools, poses, noise, dropouts, clock.

One :class:`NDISim` is the device (shared by every connection); a
:class:`raess_sim.ndi.session.Session` is the Combined API state of one link to it.

Timing (docs/protocols.md, NDI Combined API: Vicra poses at ~20 Hz, frame counter at 60 Hz): poses are measured at
``rate_hz`` ticks; the frame counter runs at ``frame_rate_hz``; a tick's measurement carries the frame
number of its tick (``frame_start + floor(tick * frame_rate_hz / rate_hz)``, i.e. +3 per pose at 20/60
Hz), and every BX/TX within one tick returns the same pose, noise included.

Noise: Gaussian, ``noise_rms_mm`` 3-D RMS on position (sigma = rms / sqrt 3 per axis) and
``rot_noise_deg`` RMS per axis on orientation, drawn from a generator seeded by (seed, tool, tick), so
runs are reproducible. A tool is reported MISSING when the pose source returns None (not visible), when
a scheduled or random occlusion covers the tick, or when it is outside the model's measurement volume
(then its port status also carries the out-of-volume bit 0x40).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from raess_sim.ndi.poses import (
    DEFAULT_TOOLS,
    VEGA_VOLUME,
    VICRA_VOLUME,
    MeasurementVolume,
    Pose,
    PoseSource,
    default_pose_source,
    quat_from_matrix,
    rotvec_matrix,
)
from raess_sim.ndi.replies import MISSING, PORT_OUT_OF_VOLUME, VALID


@dataclass(frozen=True)
class Model:
    """What differs between the tracker models we simulate."""

    name: str
    product: str
    firmware: str  # the "Freeze Tag:" value of VER:0
    volume: MeasurementVolume
    max_handles: int


# Default firmware strings: the Vicra one makes scikit-surgerynditracker use BX; " Polaris Vega 008"
# is in its TX list (nditracker.py, _set_use_bx_transforms), as for a real Vega on firmware 008.
MODELS = {
    "vicra": Model("vicra", "Polaris Vicra", "Polaris Vicra Rev 007", VICRA_VOLUME, 6),
    "vega": Model("vega", "Polaris Vega", "Polaris Vega 008", VEGA_VOLUME, 15),
}


@dataclass(frozen=True)
class Occlusion:
    """Tool ``tool`` is hidden for ``start_s <= t < end_s`` (simulator time)."""

    tool: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Measurement:
    status: int  # VALID or MISSING
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rms: float = 0.0
    out_of_volume: bool = False
    frame: int = 0


class NDISim:
    """The device model. ``pose_source(tool_name, t) -> 4x4 (mm) or None`` gives the truth at simulator
    time ``t`` (seconds since ``start_time``, measured by ``clock``)."""

    def __init__(
        self,
        tools: Sequence[str] = DEFAULT_TOOLS,
        pose_source: PoseSource | None = None,
        *,
        noise_rms_mm: float = 0.25,
        rot_noise_deg: float = 0.05,
        rate_hz: float = 20.0,
        frame_rate_hz: float = 60.0,
        model: str = "vicra",
        firmware: str | None = None,
        occlusions: Sequence[Occlusion] = (),
        dropout_probability: float = 0.0,
        volume: MeasurementVolume | None = None,
        seed: int = 0,
        frame_start: int = 0,
        clock: Callable[[], float] = time.monotonic,
        start_time: float | None = None,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"unknown tracker model {model!r}; choose from {sorted(MODELS)}")
        if rate_hz <= 0 or frame_rate_hz <= 0:
            raise ValueError("rates must be positive")
        if not 0.0 <= dropout_probability <= 1.0:
            raise ValueError("dropout_probability must be in [0, 1]")
        self.model = MODELS[model]
        self.tools = tuple(tools)
        self.pose_source: PoseSource = pose_source or default_pose_source
        self.noise_rms_mm = noise_rms_mm
        self.rot_noise_deg = rot_noise_deg
        self.rate_hz = rate_hz
        self.frame_rate_hz = frame_rate_hz
        self.firmware = firmware if firmware is not None else self.model.firmware
        self.occlusions = tuple(occlusions)
        self.dropout_probability = dropout_probability
        self.volume = volume or self.model.volume
        self.seed = seed
        self.frame_start = frame_start
        self.clock = clock
        self.start_time = clock() if start_time is None else start_time
        self._lock = threading.Lock()
        self._cache: dict[int, tuple[int, Measurement]] = {}

    # -- time ---------------------------------------------------------------------------------------
    def now(self) -> float:
        """Simulator time in seconds."""
        return self.clock() - self.start_time

    def tick(self) -> int:
        return max(0, math.floor(self.now() * self.rate_hz))

    def frame_of_tick(self, tick: int) -> int:
        return self.frame_start + math.floor(tick * self.frame_rate_hz / self.rate_hz + 1e-9)

    def time_of_frame(self, frame: int) -> float:
        """Simulator time of the measurement that carries ``frame`` (for ground-truth comparisons)."""
        return (frame - self.frame_start) / self.frame_rate_hz

    # -- text ---------------------------------------------------------------------------------------
    def version_text(self, which: int = 0) -> str:
        """VER reply text: lines separated by LF; scikit-surgerynditracker reads the ``Freeze Tag:`` line."""
        return (
            f"{self.model.product} Control Firmware\n"
            "NDI S/N: SIM-00001\n"
            "Characterization Date: 01/01/25\n"
            f"Freeze Tag: {self.firmware}\n"
            "Freeze Date: 01/01/25\n"
            "(C) Northern Digital Inc. (simulated by raess_sim)\n"
        )

    # -- measurements -------------------------------------------------------------------------------
    def tool_name(self, index: int) -> str | None:
        return self.tools[index] if 0 <= index < len(self.tools) else None

    def measure(self, index: int, tick: int | None = None) -> Measurement:
        """The measurement of tool ``index`` (0-based, in PHRQ order) at ``tick`` (default: now)."""
        tick = self.tick() if tick is None else tick
        with self._lock:
            cached = self._cache.get(index)
            if cached is not None and cached[0] == tick:
                return cached[1]
        result = self._measure(index, tick)
        with self._lock:
            self._cache[index] = (tick, result)
        return result

    def _occluded(self, name: str, t: float, rng: np.random.Generator) -> bool:
        if any(o.tool == name and o.start_s <= t < o.end_s for o in self.occlusions):
            return True
        return self.dropout_probability > 0 and rng.random() < self.dropout_probability

    def _measure(self, index: int, tick: int) -> Measurement:
        frame = self.frame_of_tick(tick)
        name = self.tool_name(index)
        if name is None:
            return Measurement(MISSING, frame=frame)
        t = tick / self.rate_hz
        rng = np.random.default_rng((self.seed, index, tick))
        truth: Pose | None = self.pose_source(name, t)
        if truth is None or self._occluded(name, t, rng):
            return Measurement(MISSING, frame=frame)
        truth = np.asarray(truth, dtype=float)
        if not self.volume.contains(truth[:3, 3]):
            return Measurement(MISSING, out_of_volume=True, frame=frame)
        pos = truth[:3, 3] + rng.normal(0.0, self.noise_rms_mm / math.sqrt(3), 3)
        rot = truth[:3, :3] @ rotvec_matrix(rng.normal(0.0, math.radians(self.rot_noise_deg), 3))
        rms = self.noise_rms_mm * (0.8 + 0.4 * rng.random())
        return Measurement(
            VALID, quat_from_matrix(rot), (float(pos[0]), float(pos[1]), float(pos[2])), rms, frame=frame
        )

    def port_status_bits(self, m: Measurement) -> int:
        return PORT_OUT_OF_VOLUME if m.out_of_volume else 0
