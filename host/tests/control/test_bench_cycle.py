"""``raess bench cycle`` measures the loop where the simulated OR's run spends its time: following, with the
hyperboloid's axis-line constraint binding. If its rig stopped following (a changed config, a renamed
signal) the bench would time idle cycles; this keeps it honest. Times are the bench's business, not this."""

from __future__ import annotations

from collections import Counter

import pytest
from raess.bench_cycle import cycle_times

pytestmark = pytest.mark.timeout(120)


def test_the_bench_rig_follows_inside_the_fixture() -> None:
    layers: Counter = Counter()
    times = cycle_times(600, layers=layers)  # raises if the loop followed in fewer than half the cycles
    assert len(times) == 600 and (times > 0).all()
    assert sum(n for name, n in layers.items() if name.startswith("hyperboloid.axis_line")) > 300
