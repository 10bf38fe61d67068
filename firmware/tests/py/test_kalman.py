"""The firmware's adaptive IMU filter (src/kalman.c, paper 1 Sec. III.B, Fig. 5) against filterpy and
against the filterpy-based reference of the same algorithm (kalman_ref.py), and its five required
behaviours (firmware issue, item 1).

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
    assert np.count_nonzero(ref["outcome"] == REJECTED) >= 8  # the vectors do exercise the gate
    assert np.max(np.abs(from_q8(out["x"]) - ref["x"])) <= X_TOL
    assert np.max(np.abs(from_q4(out["r"]) / ref["r"] - 1)) <= REL_TOL
    assert np.max(np.abs(from_q4(out["p"]) / ref["p"] - 1)) <= REL_TOL


def _noise_step_run(seed: int, n: int = 4000, k: int = 2000) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    q, r0 = DEFAULT.q * 1e-6, DEFAULT.r_init * 1e-6
    rng = np.random.default_rng(seed)
    truth = 9.81 + np.cumsum(rng.normal(0.0, np.sqrt(q), n))
    z = truth + rng.normal(0.0, 1.0, n) * np.where(np.arange(n) < k, np.sqrt(r0), np.sqrt(10 * r0))
    return truth, z, fw(DEFAULT).run(to_q8(z))["r"], 10 * r0


@pytest.mark.timeout(120)
def test_estimated_r_follows_a_x10_noise_step() -> None:
    """R steps x10 at k: 200 samples later R-hat is within 20 % of the truth. A single sample of a
    Sage-Husa estimate with b = 0.97 carries ~17 % (1 sigma) of estimator noise by itself, so the check
    is on R-hat averaged over the next 200 samples, for 18 of 20 seeds, and on the median at +200."""
    k = 2000
    at, window = [], []
    for seed in range(20):
        _, _, r, truth_r = _noise_step_run(seed, k=k)
        rr = from_q4(r) / truth_r
        at.append(rr[k + 200])
        window.append(rr[k + 200 : k + 400].mean())
    assert abs(np.median(at) - 1) < 0.2, at
    assert sum(abs(w - 1) < 0.2 for w in window) >= 18, window


@pytest.mark.timeout(120)
@pytest.mark.parametrize("seed", range(5))
def test_adaptive_rmse_beats_the_best_fixed_r(seed: int) -> None:
    truth, z, _, _ = _noise_step_run(seed)
    q, r0 = DEFAULT.q * 1e-6, DEFAULT.r_init * 1e-6
    x = from_q8(fw(DEFAULT).run(to_q8(z))["x"])
    rmse = np.sqrt(np.mean((x - truth)[1:] ** 2))
    best = np.inf
    for r_fixed in np.geomspace(r0 / 3, 30 * r0, 25):
        kf = plain_kf(q, r_fixed, float(z[0]), r_fixed)
        xs = [z[0]]
        for zz in z[1:]:
            kf.predict()
            kf.update(np.array([[zz]]))
            xs.append(kf.x[0, 0])
        best = min(best, float(np.sqrt(np.mean((np.array(xs) - truth)[1:] ** 2))))
    assert rmse < best, (rmse, best)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("seed", range(10))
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
    """Over 20 seeds: at least 18 within 10 samples, all within 15 (the stragglers are runs where the
    Sage-Husa estimate happened to sit at ~2x the true R, so the normal gain is small and no run of
    large innovations forms), and the release is what does it in most."""
    results = [_step_samples(seed, DEFAULT) for seed in range(20)]
    samples = [n for n, _ in results]
    assert sum(n <= 10 for n in samples) >= 18 and max(samples) <= 15, samples
    assert sum(RELEASED in o for _, o in results) >= 12
    # without the gate and its release the same filter follows the step only at its normal gain
    slow = [_step_samples(seed, Params(gate=False))[0] for seed in range(20)]
    assert np.median(slow) > np.median(samples)


@pytest.mark.timeout(30)
def test_r_never_below_r_min_and_s_positive() -> None:
    z = np.zeros(2000)  # a perfectly quiet input pulls R-hat towards 0 (y^2 - P- < 0)
    out = fw(DEFAULT).run(to_q8(z))
    assert out["r"].min() >= DEFAULT.r_min * 16
    assert np.all(out["x"] == 0)
