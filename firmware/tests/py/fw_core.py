"""ctypes view of ``firmware/build/lib/libraess_core.so`` (the firmware's pure cores, built by
``make -C firmware core-lib``), in the cores' own fixed-point units."""

from __future__ import annotations

import ctypes as C
import subprocess
from functools import cache
from pathlib import Path

import numpy as np
import numpy.typing as npt

FIRMWARE = Path(__file__).resolve().parents[2]
LIB = FIRMWARE / "build" / "lib" / "libraess_core.so"
ROOT = FIRMWARE.parent

KALMAN, KALMAN_PARAMS, DEBOUNCE, FORCE, SAFETY = 1, 2, 3, 4, 5
INIT, ACCEPTED, REJECTED, RELEASED = 0, 1, 2, 3
EV_NONE, EV_PRESS, EV_RELEASE = 0, 1, 2
NORMAL, SLOW, STOP = 0, 1, 2
REASON = {"NONE": 0, "POWER_ON": 1, "FORCE_HIGH": 2, "HOST_LOST": 3, "OPERATOR_STOP": 4}
CLEAR_OK, REFUSED_UNSAFE, WRONG_REASON, NOT_LATCHED = 0, 6, 7, 8

Q8 = 256.0  # filter values: Q8 of the milli-unit
Q4 = 16.0  # variances: Q4 of the micro-unit^2


@cache
def lib() -> C.CDLL:
    """Load the library, building it first (a no-op when up to date)."""
    subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), "core-lib", f"PY={ROOT / '.venv' / 'bin' / 'python'}"],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    L = C.CDLL(str(LIB))
    P, I32, U32, U16, U8 = C.c_void_p, C.c_int32, C.c_uint32, C.c_uint16, C.c_uint8
    sig = {
        "core_sizeof": (C.c_size_t, [C.c_int]),
        "core_kalman_params": (None, [P, I32, I32, I32, I32, I32, I32, C.c_int, C.c_int]),
        "kalman_init": (None, [P, P]),
        "core_kalman_run": (None, [P, P, P, I32, P, P, P, P]),
        "core_kalman_bench": (I32, [P, P, P, I32, I32]),
        "deb_init": (None, [P, U32]),
        "deb_update": (U8, [P, U8, U32, U16]),
        "core_deb_run": (None, [P, P, U32, I32, U16, P]),
        "core_deb_get": (None, [P, U32, P]),
        "force_init": (None, [P]),
        "force_configure": (None, [P, I32, I32, I32, I32]),
        "force_threshold_counts2": (U32, [I32, I32]),
        "core_force_thresholds": (None, [P, P]),
        "core_safety_force_tick": (C.c_int, [P, P, U16, U16, U16, U32, C.c_int, P]),
        "safety_init": (None, [P, U16]),
        "safety_latch": (None, [P, U8]),
        "safety_heartbeat": (U8, [P, U32, U32, U8]),
        "safety_host_age": (U32, [P, U32]),
        "safety_tick": (None, [P, U32]),
        "safety_clear": (U8, [P, U8, U32]),
        "core_safety_get": (None, [P, P]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(L, name)
        fn.restype = res
        fn.argtypes = args
    return L


def _buf(kind: int) -> C.Array[C.c_char]:
    return C.create_string_buffer(lib().core_sizeof(kind))


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


class Kalman:
    """One axis of the firmware's adaptive filter (src/kalman.c) with its parameters (ConfigCmd raw units)."""

    def __init__(
        self,
        q: int,
        r_init: int,
        r_min: int,
        forgetting: int,
        gate_sigma: int,
        release: int,
        *,
        adapt: bool = True,
        gate: bool = True,
    ) -> None:
        self.params = _buf(KALMAN_PARAMS)
        self.state = _buf(KALMAN)
        lib().core_kalman_params(self.params, q, r_init, r_min, forgetting, gate_sigma, release, adapt, gate)
        lib().kalman_init(self.state, self.params)

    def run(self, z_q8: npt.ArrayLike) -> dict[str, np.ndarray]:
        z = np.ascontiguousarray(z_q8, dtype=np.int32)
        n = len(z)
        x = np.zeros(n, np.int32)
        r = np.zeros(n, np.uint32)
        p = np.zeros(n, np.uint32)
        o = np.zeros(n, np.uint8)
        lib().core_kalman_run(self.state, self.params, _ptr(z), n, _ptr(x), _ptr(r), _ptr(p), _ptr(o))
        return {"x": x, "r": r, "p": p, "outcome": o}

    def bench(self, z_q8: np.ndarray, n: int) -> int:
        z = np.ascontiguousarray(z_q8, dtype=np.int32)
        return int(lib().core_kalman_bench(self.state, self.params, _ptr(z), len(z), n))


class Debouncer:
    def __init__(self, now: int = 0) -> None:
        self.d = _buf(DEBOUNCE)
        lib().deb_init(self.d, now & 0xFFFFFFFF)

    def run(self, raw: npt.ArrayLike, t0: int, interval: int) -> np.ndarray:
        a = np.ascontiguousarray(raw, dtype=np.uint8)
        ev = np.zeros(len(a), np.uint8)
        lib().core_deb_run(self.d, _ptr(a), t0 & 0xFFFFFFFF, len(a), interval, _ptr(ev))
        return ev

    def get(self, now: int) -> dict[str, int]:
        out = (C.c_uint32 * 5)()
        lib().core_deb_get(self.d, now & 0xFFFFFFFF, out)
        return dict(zip(("level", "presses", "releases", "prev_dur", "duration"), out, strict=True))


class Guard:
    """Force guard + safety state machine, ticked as app.c ticks them."""

    def __init__(self, eps_low: int, eps_high: int, hysteresis: int, full_scale: int, host_timeout: int = 100):
        self.force = _buf(FORCE)
        self.safety = _buf(SAFETY)
        lib().force_init(self.force)
        lib().force_configure(self.force, eps_low, eps_high, hysteresis, full_scale)
        lib().safety_init(self.safety, host_timeout)

    def tick(self, a: tuple[int, int, int], now: int = 0, watchdog: bool = False) -> dict[str, int]:
        out = (C.c_uint8 * 4)()
        zone = lib().core_safety_force_tick(self.safety, self.force, *a, now & 0xFFFFFFFF, watchdog, out)
        return {"zone": zone, "latched": out[0], "reason": out[1], "state": out[2], "permit": out[3]}

    def thresholds(self) -> tuple[int, int, int, int]:
        out = (C.c_uint32 * 4)()
        lib().core_force_thresholds(self.force, out)
        return tuple(out)  # type: ignore[return-value]

    def heartbeat(self, now: int, uptime: int, valid: bool = True) -> bool:
        return bool(lib().safety_heartbeat(self.safety, now & 0xFFFFFFFF, uptime & 0xFFFFFFFF, valid))

    def watchdog(self, now: int) -> None:
        lib().safety_tick(self.safety, now & 0xFFFFFFFF)

    def host_age(self, now: int) -> int:
        return int(lib().safety_host_age(self.safety, now & 0xFFFFFFFF))

    def clear(self, reason: int, now: int) -> int:
        return int(lib().safety_clear(self.safety, reason, now & 0xFFFFFFFF))

    def latch(self, reason: int) -> None:
        lib().safety_latch(self.safety, reason)

    def get(self) -> dict[str, int]:
        out = (C.c_uint8 * 5)()
        lib().core_safety_get(self.safety, out)
        return dict(zip(("latched", "reason", "state", "permit", "zone"), out, strict=True))
