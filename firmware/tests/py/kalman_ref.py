"""Python reference of the firmware's adaptive IMU filter (src/kalman.c), built on filterpy 2.0's
``KalmanFilter``, in floating point and SI units.

Paper 1, Sec. III.B / Fig. 5 ("filter out impurity mutation information"): per axis a random-walk model
x_k = x_{k-1} + w_k, z_k = x_k + v_k (F = H = 1), w ~ N(0, Q), v ~ N(0, R_k), with

* the innovation gate: a run = consecutive innovations beyond g/2 sigma on the same side; y^2 > g^2 S is
  an outlier and rejected (prediction only) unless the run has grown past N; then, and for an inlier
  that is the RUN_CONFIRM-th or later of a run, the sample is released: P- += y^2 and a normal update
  (no R adaptation);
* Sage-Husa adaptation of R with forgetting factor b (Sage & Husa 1969; ANCHORS.md):
  d_k = (1 - b) / (1 - b^k), R_k = (1 - d_k) R_{k-1} + d_k (y_k^2 - H P-_k H^T), R_k >= R_min;
* the first sample initialises x = z, P = R = R_init.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

INIT, ACCEPTED, REJECTED, RELEASED = 0, 1, 2, 3
RUN_CONFIRM = 2  # src/kalman.h KALMAN_RUN_CONFIRM


@dataclass(frozen=True)
class Params:
    """Filter parameters in the ConfigCmd raw units (config/raess.toml [firmware.imu] / DBC ConfigCmd)."""

    q: int = 10000  # process noise, 1e-6 (m/s^2)^2
    r_init: int = 50000  # 1e-6
    r_min: int = 1000  # 1e-6
    forgetting: int = 9700  # 1e-4
    gate_sigma: int = 400  # 1e-2 sigma
    release: int = 5
    adapt: bool = True
    gate: bool = True

    @property
    def si(self) -> tuple[float, float, float, float, float]:
        return self.q * 1e-6, self.r_init * 1e-6, self.r_min * 1e-6, self.forgetting * 1e-4, self.gate_sigma * 1e-2


def plain_kf(q: float, r: float, z0: float, p0: float) -> KalmanFilter:
    """filterpy's KalmanFilter for the 1-state random walk."""
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.F = np.array([[1.0]])
    kf.H = np.array([[1.0]])
    kf.Q = np.array([[q]])
    kf.R = np.array([[r]])
    kf.x = np.array([[z0]])
    kf.P = np.array([[p0]])
    return kf


def reference(z: np.ndarray, p: Params) -> dict[str, np.ndarray]:
    """Run the reference over measurements ``z`` (SI units); per sample: x, R, P, outcome, y, S."""
    q, r_init, r_min, b, g = p.si
    n = len(z)
    out = {k: np.zeros(n) for k in ("x", "r", "p", "y", "s")}
    outcome = np.zeros(n, np.uint8)
    kf = plain_kf(q, r_init, float(z[0]), r_init)
    r = r_init
    bk = b  # b^k for the next accepted update, k = 1
    outliers = 0
    run_neg = False
    out["x"][0], out["r"][0], out["p"][0], out["s"][0] = z[0], r, r_init, r
    for i in range(1, n):
        kf.predict()
        p_prior = float(kf.P[0, 0])
        y = float(z[i] - kf.x[0, 0])
        s = p_prior + r
        res = ACCEPTED
        if p.gate and y * y * 4 >= g * g * s:  # a large innovation: the run goes on (or starts)
            if outliers and (y < 0) != run_neg:
                outliers = 0
            run_neg = y < 0
            outliers += 1
        else:
            outliers = 0
        outlier = p.gate and y * y > g * g * s
        if outliers > p.release or (not outlier and outliers >= RUN_CONFIRM):
            kf.P = np.array([[p_prior + y * y]])  # the gate lets go: the model admits the jump
            s = float(kf.P[0, 0]) + r
            res = RELEASED
            outliers = 0
        elif outlier:
            outcome[i] = REJECTED
            out["x"][i], out["r"][i], out["p"][i], out["y"][i], out["s"][i] = kf.x[0, 0], r, p_prior, y, s
            continue
        kf.R = np.array([[r]])
        kf.update(np.array([[z[i]]]))
        if p.adapt and res == ACCEPTED:
            d = (1.0 - b) / (1.0 - bk) if bk > 2**-16 else 1.0 - b
            bk *= b
            r = max((1.0 - d) * r + d * (y * y - p_prior), r_min)
        outcome[i] = res
        out["x"][i], out["r"][i], out["p"][i], out["y"][i], out["s"][i] = kf.x[0, 0], r, kf.P[0, 0], y, s
    out["outcome"] = outcome
    return out


def to_q8(z_si: np.ndarray) -> np.ndarray:
    """SI value -> the firmware filter's input: Q8 of the milli-unit."""
    return np.round(np.asarray(z_si) * 1000.0 * 256.0).astype(np.int32)


def from_q8(x_q8: np.ndarray) -> np.ndarray:
    return np.asarray(x_q8, dtype=np.float64) / 256000.0


def from_q4(v_q4: np.ndarray) -> np.ndarray:
    """Q4 of the micro-unit^2 -> SI variance."""
    return np.asarray(v_q4, dtype=np.float64) / 16.0 * 1e-6


def random_walk(n: int, q: float, r: float, seed: int, x0: float = 9.81) -> tuple[np.ndarray, np.ndarray]:
    """A truth that follows the filter's own model, and its measurements."""
    rng = np.random.default_rng(seed)
    truth = x0 + np.cumsum(rng.normal(0.0, np.sqrt(q), n))
    return truth, truth + rng.normal(0.0, np.sqrt(r), n)


def away_from_gate(z: np.ndarray, p: Params, margin: float = 0.03, rounds: int = 50) -> np.ndarray:
    """Nudge samples whose normalised innovation is within ``margin`` of the gate, so that float and
    fixed point cannot decide differently on a knife edge (the vectors test the arithmetic, not that)."""
    z = np.array(z, dtype=np.float64)
    g = p.gate_sigma * 1e-2
    for _ in range(rounds):
        ref = reference(z, p)
        with np.errstate(divide="ignore", invalid="ignore"):
            nis = np.abs(ref["y"]) / np.sqrt(ref["s"])
        close = np.nonzero(np.abs(nis[1:] - g) < margin * g)[0]
        if len(close) == 0:
            return z
        i = close[0] + 1
        z[i] += np.sign(ref["y"][i]) * 0.1 * g * np.sqrt(ref["s"][i])  # push further out
    raise RuntimeError("could not move the vectors away from the gate")
