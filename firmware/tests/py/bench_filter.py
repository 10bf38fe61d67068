"""Benchmark: one step of the firmware's fixed-point adaptive filter (src/kalman.c, native build of the
core library) against one step of filterpy's ``KalmanFilter`` (predict + update) for the same 1-state
model (paper 1, Sec. III.B). ``main()`` prints both and the ratio; ``make bench`` runs it."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fw_core import Kalman
from kalman_ref import Params, plain_kf, random_walk, to_q8


def time_firmware(z_q8: np.ndarray, steps: int, p: Params) -> float:
    """Seconds per step of the C filter (batch call: ctypes overhead amortised)."""
    k = Kalman(p.q, p.r_init, p.r_min, p.forgetting, p.gate_sigma, p.release)
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        k.bench(z_q8, steps)
        best = min(best, time.perf_counter() - t0)
    return best / steps


def time_filterpy(z: np.ndarray, steps: int, p: Params) -> float:
    """Seconds per predict + update of filterpy's KalmanFilter."""
    q, r, *_ = p.si
    kf = plain_kf(q, r, float(z[0]), r)
    zs = [np.array([[v]]) for v in z[:steps]]
    t0 = time.perf_counter()
    for zz in zs:
        kf.predict()
        kf.update(zz)
    return (time.perf_counter() - t0) / len(zs)


def main() -> int:
    p = Params()
    _, z = random_walk(20000, p.q * 1e-6, p.r_init * 1e-6, seed=7)
    fw = time_firmware(to_q8(z), 2_000_000, p)
    fp = time_filterpy(z, 20000, p)
    print(f"firmware kalman_step (native, fixed point): {fw * 1e9:9.1f} ns/step")
    print(f"filterpy KalmanFilter predict+update:       {fp * 1e9:9.1f} ns/step")
    print(f"ratio filterpy / firmware:                   {fp / fw:9.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
