"""Clearance, bounding-sphere collision check (eqs. 15-21), smoothing (eqs. 8-14) and its repair."""

from __future__ import annotations

import numpy as np
import pytest
from ct_samples import tube_phantom
from raess.planning.collision import TissueMap, bounding_sphere_check, certify_segments, sample_polyline
from raess.planning.planner import PlanningError, PlanOptions, plan
from raess.planning.smoothing import savgol_path, smooth_and_repair
from raess.planning.volume import Volume

SPACING = (0.6, 0.7, 1.1)


def phantom(**kw) -> tuple[Volume, tuple[int, int, int], tuple[int, int, int]]:
    hu, s, t = tube_phantom(**kw)
    return Volume(hu, SPACING), s, t


def dense_distance(plan_, step: float = 0.05) -> np.ndarray:
    tissue = TissueMap(plan_.volume, ~plan_.grid.airway)
    pts, _ = sample_polyline(plan_.path_mm, step)
    return tissue.distance(pts, plan_.options.radius_mm + 1.0)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("diameter", [1.0, 3.0, 5.0])
def test_no_output_path_passes_closer_to_tissue_than_the_scope_radius(diameter: float) -> None:
    v, s, t = phantom()
    p = plan(v, s, t, PlanOptions(diameter))
    assert p.check.ok and len(p.path_mm) > 10
    d = dense_distance(p)  # every 0.05 mm along the output, not only at the D/2 samples
    assert d.min() >= p.options.radius_mm - 1e-6, d.min()
    assert p.min_clearance_mm >= p.options.radius_mm - 1e-6
    np.testing.assert_allclose(p.path_mm[0], v.voxel_to_mm(s))
    np.testing.assert_allclose(p.path_mm[-1], v.voxel_to_mm(t))


@pytest.mark.timeout(60)
def test_a_planted_obstacle_is_caught_by_the_bounding_sphere_check() -> None:
    v, s, t = phantom()
    p = plan(v, s, t, PlanOptions(2.0))
    obstacle = ~p.grid.airway
    k = len(p.raw_mm) // 2
    ijk = v.mm_to_voxel(p.raw_mm[k])
    planted = obstacle.copy()
    planted[ijk[2], ijk[1], ijk[0] + 1] = True  # one tissue voxel next to the path
    clean = bounding_sphere_check(p.path_mm, TissueMap(v, obstacle), 2.0)
    hit = bounding_sphere_check(p.path_mm, TissueMap(v, planted), 2.0)
    assert clean.ok and not hit.ok
    assert np.abs(hit.samples_mm[hit.colliding] - p.raw_mm[k]).max() < 2.0
    assert not certify_segments(p.path_mm, TissueMap(v, planted), 1.0).all()


@pytest.mark.timeout(30)
def test_bounding_sphere_sampling_is_every_half_diameter() -> None:
    v = Volume(np.full((10, 10, 40), -1000, np.int16), (1.0, 1.0, 1.0))
    r = bounding_sphere_check(
        np.array([[0.0, 5.0, 5.0], [30.0, 5.0, 5.0]]), TissueMap(v, np.zeros((10, 10, 40), bool)), 4
    )
    assert r.step_mm == 2.0 and len(r.samples_mm) == 16 and r.ok


@pytest.mark.timeout(30)
def test_a_smoothed_segment_that_collides_is_repaired() -> None:
    # a raw path turning in the corner of two tissue walls 3 mm away: the cubic fit overshoots into them
    v = Volume(np.full((3, 30, 30), -1000, np.int16), (1.0, 1.0, 1.0))
    obstacle = np.zeros((3, 30, 30), bool)
    obstacle[:, 16:, :] = True  # [z, y, x]: the wall y >= 16
    obstacle[:, :, 16:] = True  # and the wall x >= 16
    leg1 = [[x, 13.0, 1.0] for x in range(0, 13)]
    leg2 = [[13.0, y, 1.0] for y in range(13, -1, -1)]
    raw = np.array(leg1 + leg2, float)
    tissue = TissueMap(v, obstacle)
    radius = float(np.sqrt(9 - 0.25)) - 0.01  # the raw legs (3 mm off, 1 mm steps) just pass
    assert certify_segments(raw, tissue, radius).all()
    assert not certify_segments(savgol_path(raw), tissue, radius).all()  # plain smoothing collides
    path, restored = smooth_and_repair(raw, lambda q: certify_segments(q, tissue, radius))
    assert certify_segments(path, tissue, radius).all()
    assert bounding_sphere_check(path, tissue, 2 * radius).ok
    assert 0 < restored < len(raw)
    assert restored <= 12  # only around the corner


@pytest.mark.timeout(60)
def test_clearance_cost_keeps_the_path_away_from_the_wall() -> None:
    v, s, t = phantom()
    plain = plan(v, s, t, PlanOptions(1.0))
    kept = plan(v, s, t, PlanOptions(1.0, cost_weight=5.0, cost_margin_mm=4.0))
    assert kept.search.cost >= kept.search.length_mm >= plain.search.length_mm - 1e-9
    mean = lambda p: float(np.mean(p.clearance[tuple(p.search.path_zyx.T)]))  # noqa: E731
    assert mean(kept) > mean(plain)


@pytest.mark.timeout(60)
def test_no_path_reasons() -> None:
    v, s, t = phantom()
    with pytest.raises(PlanningError, match=r"start voxel .* inside tissue") as e:
        plan(v, (0, 0, 5), t, PlanOptions(1.0))
    assert e.value.reason == "start-in-tissue"
    with pytest.raises(PlanningError) as e:
        plan(v, s, (0, 0, 5), PlanOptions(1.0))
    assert e.value.reason == "target-in-tissue"
    hu = v.hu.copy()
    hu[20] = 40  # a wall across the tube
    with pytest.raises(PlanningError, match="not connected") as e:
        plan(Volume(hu, SPACING), s, t, PlanOptions(1.0))
    assert e.value.reason == "not-connected"
    with pytest.raises(PlanningError, match="outside the CT") as e:
        plan(v, s, (99, 0, 0), PlanOptions(1.0))
    with pytest.raises(PlanningError, match="too narrow") as e:
        plan(v, s, t, PlanOptions(30.0))
    assert e.value.reason == "too-narrow" and e.value.narrowest is not None
    assert 0 < e.value.narrowest.widest_diameter_mm < 30.0
