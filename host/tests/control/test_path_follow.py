"""The planned-path follower as the control loop drives it: the reference stays on the path at the
execution speed, never faster than the fixtures allow, holds at zero allowed speed, and re-engages from
where the robot is."""

from __future__ import annotations

import numpy as np
import pytest
from raess.control.path_follow import PathFollower

pytestmark = pytest.mark.timeout(30)
T = 1 / 125


def l_path() -> np.ndarray:
    down = np.column_stack([np.zeros(40), np.zeros(40), -np.linspace(0, 40, 40)])
    a = np.linspace(0, np.pi / 2, 30)[1:]
    bend = np.column_stack([10 - 10 * np.cos(a), np.zeros_like(a), -40 - 10 * np.sin(a)])
    return np.vstack([down, bend])


def drive(f: PathFollower, ref: np.ndarray, cycles: int, allowed: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """What the loop does each cycle: target, velocity(target - ref), ref += v T (the robot at the ref)."""
    refs, speeds = [], []
    for _ in range(cycles):
        target = f.target(np.zeros(3), np.array([0, 0, -1.0]), ref)
        v = f.velocity(target - ref, allowed)
        ref = ref + v * T
        refs.append(ref)
        speeds.append(float(np.linalg.norm(v)))
    return np.array(refs), np.array(speeds)


def test_the_reference_runs_on_the_path_at_the_execution_speed_and_stops_at_the_end() -> None:
    path = l_path()
    f = PathFollower.with_approach(np.array([0.0, 0.0, 20.0]), path, speed=5.0, period=T)
    assert f.approach_mm == pytest.approx(20.0)
    n = int((f.length_mm / 5.0 + 1.0) / T)
    refs, speeds = drive(f, np.array([0.0, 0.0, 20.0]), n)
    assert speeds.max() <= 5.0 + 1e-9
    assert np.median(speeds[10:-200]) == pytest.approx(5.0, rel=1e-3)
    off = [f.project(r)[1] for r in refs]
    assert max(off) < 1e-6, "the reference left the path"
    assert np.linalg.norm(refs[-1] - path[-1]) < 1e-9 and f.done
    assert f.status()["progress_mm"] == pytest.approx(f.length_mm - 20.0, abs=0.01)


def test_never_faster_than_the_fixtures_allow_and_holds_at_zero() -> None:
    f = PathFollower(l_path(), speed_mm_s=5.0, period_s=T)
    refs, speeds = drive(f, l_path()[0].copy(), 100, allowed=1.0)
    assert speeds.max() <= 1.0 + 1e-9 and f.s_mm == pytest.approx(
        99 * T * 1.0, rel=1e-3
    )  # the last step not yet projected
    held, speeds0 = drive(f, refs[-1], 50, allowed=0.0)
    assert speeds0.max() == 0.0 and np.allclose(held, refs[-1]) and f.s_mm == pytest.approx(100 * T * 1.0)


def test_re_engaging_off_the_path_returns_to_it_and_keeps_the_progress() -> None:
    f = PathFollower(l_path(), speed_mm_s=5.0, period_s=T)
    refs, _ = drive(f, l_path()[0].copy(), 500)  # 20 mm down
    s = f.s_mm
    tip = refs[-1] + np.array([1.5, 0.0, 0.0])  # the loop re-engages from the measured tip, off the path
    back, speeds = drive(f, tip, 200)
    assert speeds.max() <= 5.0 + 1e-9
    assert f.project(back[-1])[1] < 0.01 and f.s_mm > s  # back on the path, further along, not restarted
    assert f.s_mm < s + 200 * T * 5.0 + 1e-6


def test_bad_paths_are_rejected() -> None:
    with pytest.raises(ValueError, match="two distinct points"):
        PathFollower(np.zeros((3, 3)), 5.0, T)
    with pytest.raises(ValueError, match="speed"):
        PathFollower(l_path(), 0.0, T)
