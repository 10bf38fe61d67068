"""The firmware's adaptive IMU filter (src/kalman.c, paper 1 Sec. III.B, Fig. 5) against filterpy and
against the filterpy-based reference of the same algorithm (kalman_ref.py), and its five required
behaviours, each for every seed tested (readings: docs/paper-notes.md, "Kalman criteria readings").

Vectors are generated here from fixed seeds rather than committed: the inputs are a pure function of the
seed and the expected outputs come from filterpy at test time, so they can never be stale.

Tolerances (fixed point Q8 of the milli-unit for x, Q4 of the micro-unit^2 for P and R):
* estimate: |x_fw - x_ref| <= 1e-4 m/s^2 (1/10 of the ImuAccel LSB; float32 eps at 10 m/s^2 is 1e-6);
* P and R: relative error <= 1e-3;
* gate decisions: identical (inputs are nudged away from the gate's knife edge first).
"""

from __future__ import annotations

import numpy as np
import pytest
from fw_core import REJECTED, RELEASED, Kalman
from kalman_ref import Params, away_from_gate, from_q4, from_q8, plain_kf, random_walk, reference, to_q8

X_TOL = 1e-4
REL_TOL = 1e-3
DEFAULT = Params()  # config/raess.toml [firmware.imu] defaults, raw units


def fw(p: Params) -> Kalman:
    return Kalman(p.q, p.r_init, p.r_min, p.forgetting, p.gate_sigma, p.release, adapt=p.adapt, gate=p.gate)


def vectors(seed: int, n: int = 3000) -> np.ndarray:
    """Random walk around 1 g with the default noises, plus 10-sigma spikes, a 5-sigma step and a x10
    noise segment, so that gating, release and adaptation are all exercised."""
    q, r = DEFAULT.q * 1e-6, DEFAULT.r_init * 1e-6
    _, z = random_walk(n, q, r, seed)
    rng = np.random.default_rng(seed + 1000)
    z[n // 2 : n // 2 + 500] += rng.normal(0.0, np.sqrt(9 * r), 500)
    for i in rng.choice(np.arange(50, n - 50), 8, replace=False):
        z[i] += rng.choice([-1, 1]) * 10 * np.sqrt(r)
    z[n // 4 :] += 5 * np.sqrt(r)
    return z


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_plain_filter_matches_filterpy(seed: int) -> None:
    p = Params(adapt=False, gate=False)
    q, r = p.q * 1e-6, p.r_init * 1e-6
    _, z = random_walk(3000, q, r, seed)
    kf = plain_kf(q, r, float(z[0]), r)
    xs, ps = [z[0]], [r]
    for zz in z[1:]:
        kf.predict()
        kf.update(np.array([[zz]]))
        xs.append(kf.x[0, 0])
        ps.append(kf.P[0, 0])
    out = fw(p).run(to_q8(z))
    assert np.max(np.abs(from_q8(out["x"]) - np.array(xs))) <= X_TOL
    assert np.max(np.abs(from_q4(out["p"]) / np.array(ps) - 1)) <= REL_TOL


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", [1, 2])
def test_adaptive_gated_filter_matches_the_reference(seed: int) -> None:
    z = away_from_gate(vectors(seed), DEFAULT)
    ref = reference(z, DEFAULT)
    out = fw(DEFAULT).run(to_q8(z))
    assert np.array_equal(out["outcome"], ref["outcome"])
    # the vectors exercise the gate and the change detector's restart of R (seed 2 the release too)
    assert np.count_nonzero(ref["outcome"] == REJECTED) >= 6
    assert np.count_nonzero(ref["restart"]) >= 1
    assert np.max(np.abs(from_q8(out["x"]) - ref["x"])) <= X_TOL
    assert np.max(np.abs(from_q4(out["r"]) / ref["r"] - 1)) <= REL_TOL
    assert np.max(np.abs(from_q4(out["p"]) / ref["p"] - 1)) <= REL_TOL


N_RUN, K_STEP = 4000, 2000  # the x10 noise step: run length, step sample
R_SEEDS = range(40)


def _noise_step_run(seed: int, n: int = N_RUN, k: int = K_STEP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth (random walk with the filter's Q), measurements, and the noise itself: R = R0 up to sample
    k, 10 R0 from k on."""
    q, r0 = DEFAULT.q * 1e-6, DEFAULT.r_init * 1e-6
    rng = np.random.default_rng(seed)
    truth = 9.81 + np.cumsum(rng.normal(0.0, np.sqrt(q), n))
    v = rng.normal(0.0, 1.0, n) * np.where(np.arange(n) < k, np.sqrt(r0), np.sqrt(10 * r0))
    return truth, truth + v, v


def _r_errors(p: Params, seed: int) -> tuple[np.ndarray, float]:
    """|R-hat / R_true - 1| at every sample from +200 to +600 after the step, R_true the variance the
    noise actually had since the step; and R-hat / (10 R0) at +200."""
    _, z, v = _noise_step_run(seed)
    r = from_q4(fw(p).run(to_q8(z))["r"])
    realised = np.cumsum(v[K_STEP:] ** 2) / np.arange(1, N_RUN - K_STEP + 1)  # over samples k .. k+j
    j = np.arange(200, 601)
    return np.abs(r[K_STEP + j] / realised[j] - 1), r[K_STEP + 200] / (10 * DEFAULT.r_init * 1e-6)


@pytest.mark.timeout(120)
def test_estimated_r_follows_a_x10_noise_step() -> None:
    """R steps x10 at k: from 200 samples after it to 600, at every sample and for each of 40 seeds,
    R-hat is within 20 % of the true R.

    Reading (docs/paper-notes.md, "Kalman criteria readings"): the true R is the variance the noise
    actually had since the step, mean(v^2) over samples k .. k+j. Against the nominal 10 R0 the
    criterion is impossible for any estimator at every seed, even at +200 alone: the sample variance of
    201 Gaussian samples is outside +-20 % of its expectation with probability 4.4 % (chi^2, 201 degrees
    of freedom), so one of 20 seeds is off with probability 60 %, one of 40 with 84 %; here the noise of
    seed 2 is 25 % above nominal over those samples and that of seed 39 23 % below (seeds 2, 3 and 39
    leave +-20 % somewhere in +200 .. +600), and an estimate within 20 % of nominal there would misread
    the data. Measured worst case over the 40 seeds: 12 % (with the former b = 0.97 window: 75 %, and
    every seed fails, so the bound does test the change detector and the long window). Against the
    nominal value the estimate is checked for bias: the median of R-hat / 10 R0 at +200 over the
    seeds is within 5 % of 1 (measured -3.4 %)."""
    nominal = []
    for seed in R_SEEDS:
        err, at200 = _r_errors(DEFAULT, seed)
        assert err.max() < 0.2, (seed, int(np.argmax(err)) + 200, float(err.max()))
        nominal.append(at200)
    assert abs(np.median(nominal) - 1) < 0.05, nominal
    # the criterion separates: a Sage-Husa window of 33 (b = 0.97) is too noisy for it at every seed
    assert all(_r_errors(Params(forgetting=9700), seed)[0].max() >= 0.2 for seed in range(5))


def _fixed_r_rmse(z: np.ndarray, truth: np.ndarray, q: float, r_fixed: np.ndarray) -> np.ndarray:
    """RMSE of plain Kalman filters (the textbook predict/update of filterpy's KalmanFilter, tested
    equal above) with each fixed R, run side by side."""
    x = np.full(len(r_fixed), z[0])
    p = r_fixed.copy()
    sq = np.zeros(len(r_fixed))
    for zz, tt in zip(z[1:], truth[1:], strict=True):
        p = p + q
        k = p / (p + r_fixed)
        x = x + k * (zz - x)
        p = (1 - k) * p
        sq += (x - tt) ** 2
    return np.sqrt(sq / (len(z) - 1))


@pytest.mark.timeout(120)
def test_adaptive_rmse_beats_the_best_fixed_r() -> None:
    """Over the x10 noise-step run, for each of 20 seeds, the adaptive filter's RMSE is below that of
    the best of 25 fixed-R filters (R0/3 .. 30 R0), the best chosen with hindsight per seed."""
    q, r0 = DEFAULT.q * 1e-6, DEFAULT.r_init * 1e-6
    for seed in range(20):
        truth, z, _ = _noise_step_run(seed)
        x = from_q8(fw(DEFAULT).run(to_q8(z))["x"])
        rmse = np.sqrt(np.mean((x - truth)[1:] ** 2))
        best = float(_fixed_r_rmse(z, truth, q, np.geomspace(r0 / 3, 30 * r0, 25)).min())
        assert rmse < best, (seed, rmse, best)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", range(20))
def test_a_10_sigma_spike_moves_the_estimate_less_than_10_percent(seed: int) -> None:
    q, r = DEFAULT.q * 1e-6, DEFAULT.r_init * 1e-6
    _, z = random_walk(400, q, r, 100 + seed)
    s, spike = 300, 10 * np.sqrt(r)
    z[s] += spike
    x = from_q8(fw(DEFAULT).run(to_q8(z))["x"])
    assert abs(x[s] - x[s - 1]) < 0.1 * spike
    # without the gate the same filter follows the spike: the test measures the gate
    ungated = from_q8(fw(Params(gate=False)).run(to_q8(z))["x"])
    assert abs(ungated[s] - ungated[s - 1]) > 0.2 * spike


def _step_samples(seed: int, p: Params) -> tuple[int, np.ndarray]:
    """Samples until a 5-sigma step reaches 90 % of its height, and the outcomes after it."""
    q, r = DEFAULT.q * 1e-6, DEFAULT.r_init * 1e-6
    _, z = random_walk(400, q, r, 200 + seed)
    s, height = 300, 5 * np.sqrt(r)
    base = from_q8(fw(p).run(to_q8(z))["x"])
    z[s:] += height
    out = fw(p).run(to_q8(z))
    reached = np.nonzero(from_q8(out["x"][s:]) - base[s:] >= 0.9 * height)[0]
    return int(reached[0]) + 1 if len(reached) else 10**6, out["outcome"][s : s + 10]


@pytest.mark.timeout(60)
def test_a_genuine_5_sigma_step_is_followed_within_10_samples() -> None:
    """For each of 20 seeds within 10 samples (measured: at most 7). A 5-sigma step of R is ~4 sigma of
    S, right at the gate: about half its samples are outliers, and the gate lets go at the run's
    third sample (gate_release = 2). The former stragglers (18 of 20 within 10) were runs where the
    b = 0.97 estimate of R sat at ~2x the truth; the 1000-sample window holds it within a few %."""
    results = [_step_samples(seed, DEFAULT) for seed in range(20)]
    samples = [n for n, _ in results]
    assert max(samples) <= 10, samples
    # the gate did hold step samples back, and its release let the step through
    assert sum(REJECTED in o for _, o in results) >= 10
    assert sum(RELEASED in o for _, o in results) >= 10
    held = [_step_samples(seed, Params(release=255))[0] for seed in range(20)]
    assert np.median(held) > np.median(samples), (held, samples)
    # without the gate and its release the same filter follows the step only at its normal gain
    slow = [_step_samples(seed, Params(gate=False))[0] for seed in range(20)]
    assert np.median(slow) > np.median(samples)


@pytest.mark.timeout(30)
def test_r_never_below_r_min_and_s_positive() -> None:
    z = np.zeros(2000)  # a perfectly quiet input pulls R-hat towards 0 (y^2 - P- < 0)
    out = fw(DEFAULT).run(to_q8(z))
    assert out["r"].min() >= DEFAULT.r_min * 16
    assert np.all(out["x"] == 0)
