"""The world's CT phantom on the real InVesalius head CT: air where the planner starts, tissue in bone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from raess.planning.loaders import load_ct
from raess_sim.world.ct_phantom import CTPhantom

pytestmark = pytest.mark.timeout(120)
CT = Path("/usr/share/doc/invesalius-examples/examples/Cranium.inv3")


@pytest.fixture(scope="module")
def phantom() -> CTPhantom:
    assert CT.exists(), f"{CT} missing: the bootstrap installs Debian's invesalius-examples"
    vol = load_ct(CT)
    start = vol.voxel_to_mm(np.array([149, 239, 16]))  # in front of the nostril (the planner's example)
    return CTPhantom.placed_at(vol, start, np.array([100.0, 0.0, 50.0]))


def test_the_planner_start_is_free_air_at_the_world_nostril(phantom: CTPhantom) -> None:
    depth, direction = phantom.penetration(np.array([100.0, 0.0, 50.0]), 1.0)
    assert depth == 0.0 and not direction.any()


def test_deep_in_the_skull_is_tissue_and_pushes_out(phantom: CTPhantom) -> None:
    vol = phantom.volume
    hu = vol.hu
    z, y, x = np.argwhere(hu > 700)[len(np.argwhere(hu > 700)) // 2]  # a bone voxel
    p_ct = vol.voxel_to_mm(np.array([x, y, z]))
    p_world = (phantom.world_from_ct @ np.append(p_ct, 1.0))[:3]
    depth, direction = phantom.penetration(p_world, 1.0)
    assert depth > 1.0 and np.isclose(np.linalg.norm(direction), 1.0)
    # moving along the push-back direction reduces the indentation
    assert phantom.penetration(p_world + 0.5 * direction, 1.0)[0] < depth


def test_outside_the_scan_is_free(phantom: CTPhantom) -> None:
    assert phantom.penetration(np.array([5000.0, 0.0, 0.0]), 2.0)[0] == 0.0
