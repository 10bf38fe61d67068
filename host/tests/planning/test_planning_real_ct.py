"""The real head CT of Debian's invesalius-examples: the example query from in front of the nostril to the
sphenoid region (voxels (x, y, z) = (149, 239, 16) -> (133, 149, 30))."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from raess.planning.clearance import clearance_field
from raess.planning.collision import TissueMap, sample_polyline
from raess.planning.endoscopy import render_flythrough
from raess.planning.grid import build_grid
from raess.planning.loaders import load_ct
from raess.planning.planner import PlanningError, PlanOptions, narrowest_between, plan
from scipy import ndimage

INV3 = Path("/usr/share/doc/invesalius-examples/examples/Cranium.inv3")
START, TARGET = (149, 239, 16), (133, 149, 30)  # (x, y, z) voxels
S, T = START[::-1], TARGET[::-1]


@pytest.fixture(scope="module")
def ct():
    v = load_ct(INV3)
    g = build_grid(v, S)
    return v, g, clearance_field(g.airway, v.spacing_zyx)


def independent_bottleneck(clearance: np.ndarray) -> float:
    """Largest r with start and target 26-connected through voxels of clearance >= r (binary search with
    scipy's connected-component labelling; no search code of ours)."""
    values = np.unique(clearance[clearance > 0])
    lo, hi = 0, int(np.searchsorted(values, min(clearance[S], clearance[T]), side="right")) - 1
    structure = np.ones((3, 3, 3), bool)
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lab, _ = ndimage.label(clearance >= values[mid], structure=structure)
        if lab[S] and lab[S] == lab[T]:
            lo = mid
        else:
            hi = mid - 1
    return float(values[lo])


@pytest.mark.timeout(120)
def test_widest_scope_matches_an_independent_bottleneck(ct) -> None:
    v, _, c = ct
    narrow = narrowest_between(v, c, S, T)
    assert narrow is not None
    independent = 2 * independent_bottleneck(c)
    one_voxel = min(v.spacing)
    assert abs(narrow.widest_diameter_mm - independent) <= one_voxel, (narrow, independent)
    # the narrowest point lies on the airway between the two points and is as tight as reported
    assert c[narrow.voxel_xyz[::-1]] == pytest.approx(narrow.clearance_mm)
    assert narrow.clearance_mm >= narrow.widest_diameter_mm / 2


@pytest.mark.timeout(120)
def test_a_slightly_narrower_scope_gets_a_clear_smoothed_path_that_renders(ct, tmp_path: Path) -> None:
    v, _, c = ct
    widest = narrowest_between(v, c, S, T).widest_diameter_mm
    p = plan(v, START, TARGET, PlanOptions(0.95 * widest))
    assert p.check.ok
    tissue = TissueMap(v, ~p.grid.airway)
    dense, _ = sample_polyline(p.path_mm, 0.05)
    assert tissue.distance(dense, p.options.radius_mm + 1).min() >= p.options.radius_mm
    assert 100 < p.length_mm < p.search.length_mm  # smoothing shortens the staircase
    files = render_flythrough(p, tmp_path, n_frames=4, size=(96, 72))
    frames = sorted(files["frames"].glob("*.png"))
    assert len(frames) == 4 and files["animation"].stat().st_size > 0
    for f in frames:
        px = np.asarray(Image.open(f))
        assert px.shape == (72, 96, 3) and px.std() > 5, f"{f} looks blank"
    assert Image.open(files["contact_sheet"]).size[0] > 96


@pytest.mark.timeout(120)
def test_a_wider_scope_is_refused_with_the_reason(ct) -> None:
    v, _, c = ct
    narrow = narrowest_between(v, c, S, T)
    with pytest.raises(PlanningError, match=r"too narrow; the widest scope that can pass is") as e:
        plan(v, START, TARGET, PlanOptions(1.05 * narrow.widest_diameter_mm))
    assert e.value.reason == "too-narrow"
    assert e.value.narrowest == narrow
