"""Python reference of the firmware's adaptive IMU filter (src/kalman.c), built on filterpy 2.0's
``KalmanFilter``, in floating point and SI units.

Paper 1, Sec. III.B / Fig. 5 ("filter out impurity mutation information"): per axis a random-walk model
x_k = x_{k-1} + w_k, z_k = x_k + v_k (F = H = 1), w ~ N(0, Q), v ~ N(0, R_k), with

* large innovations: y^2 >= (g/2)^2 S; outliers: y^2 > g^2 S;
* a change detector for a rise of the noise variance: Page's CUSUM (Page 1954; Basseville & Nikiforov
  1993, Sec. 2.2) on the large indicator, C = max(0, C + CUSUM_UP) or max(0, C - 1); the segment is the
  samples since C left 0, their y^2 summed; at C >= CUSUM_ALARM (alarm sample not in the segment) R
  restarts from the segment: R = max(mean(y^2) - P-, R_min), worth its m samples (n = m),
  P- = max(P-, R), C = 0;
* the innovation gate: a run = consecutive large innovations on the same side; an outlier is rejected
  (prediction only) unless it is the (N+1)-th or later of a run; that sample, inlier or outlier, is
  released: P- += y^2 and a normal update (no R adaptation);
* Sage-Husa adaptation of R (Sage & Husa, JACC 1969) on the accepted samples with the weight
  d = 1/n, n = min(accepted updates since the (re)start, W), W = round(1 / (1 - b)) the window of the
  forgetting factor b: R = (1 - d) R + d (y^2 - H P- H^T), R >= R_min (the running mean of the first W
  updates, then exponential forgetting with factor 1 - 1/W);
* the first sample initialises x = z, P = R = R_init.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

INIT, ACCEPTED, REJECTED, RELEASED = 0, 1, 2, 3
CUSUM_UP, CUSUM_ALARM = 4, 28  # src/kalman.h KALMAN_CUSUM_UP, KALMAN_CUSUM_ALARM


@dataclass(frozen=True)
class Params:
    """Filter parameters in the ConfigCmd raw units (config/raess.toml [firmware.imu] / DBC ConfigCmd)."""

    q: int = 10000  # process noise, 1e-6 (m/s^2)^2
    r_init: int = 50000  # 1e-6
    r_min: int = 1000  # 1e-6
    forgetting: int = 9990  # 1e-4
    gate_sigma: int = 400  # 1e-2 sigma
    release: int = 2
    adapt: bool = True
    gate: bool = True

    @property
    def window(self) -> int:
        """W = round(1 / (1 - b)), b clamped to 0.5 .. 0.9999 (src/kalman.c kalman_params)."""
        den = 10000 - min(max(self.forgetting, 5000), 9999)
        return (10000 + den // 2) // den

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
    """Run the reference over measurements ``z`` (SI units); per sample: x, R, P, outcome, y, S, and
    whether the change detector restarted R."""
    q, r_init, r_min, _, g = p.si
    n = len(z)
    out = {k: np.zeros(n) for k in ("x", "r", "p", "y", "s")}
    outcome = np.zeros(n, np.uint8)
    restart = np.zeros(n, bool)
    kf = plain_kf(q, r_init, float(z[0]), r_init)
    r = r_init
    n_upd = 0  # accepted updates of R since its (re)start
    outliers = 0
    run_neg = False
    cusum, seg, seg_n = 0, 0.0, 0
    out["x"][0], out["r"][0], out["p"][0], out["s"][0] = z[0], r, r_init, r
    for i in range(1, n):
        kf.predict()
        p_prior = float(kf.P[0, 0])
        y = float(z[i] - kf.x[0, 0])
        s = p_prior + r
        large = (p.gate or p.adapt) and y * y * 4 >= g * g * s
        outlier = p.gate and y * y > g * g * s
        if p.gate and large:  # the run goes on (or starts)
            if outliers and (y < 0) != run_neg:
                outliers = 0
            run_neg = y < 0
            outliers += 1
        else:
            outliers = 0
        if p.adapt:
            if large:
                if cusum == 0:
                    seg, seg_n = 0.0, 0
                cusum += CUSUM_UP
            elif cusum:
                cusum -= 1
            if cusum >= CUSUM_ALARM:  # the noise has risen: R from the segment alone
                r = max(seg / seg_n - p_prior, r_min)
                n_upd, cusum = seg_n, 0
                restart[i] = True
                p_prior = max(p_prior, r)
                kf.P = np.array([[p_prior]])
                s = p_prior + r
            elif cusum and seg_n < 255:
                seg += y * y
                seg_n += 1
        res = ACCEPTED
        if outliers > p.release:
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
            n_upd = min(n_upd + 1, p.window)
            r = max(r + (y * y - s) / n_upd, r_min)  # = (1 - 1/n) R + (1/n) (y^2 - P-)
        outcome[i] = res
        out["x"][i], out["r"][i], out["p"][i], out["y"][i], out["s"][i] = kf.x[0, 0], r, kf.P[0, 0], y, s
    out["outcome"] = outcome
    out["restart"] = restart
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
