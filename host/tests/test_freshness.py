"""The sender-clock model's window minimum equals a brute-force minimum over the window (hypothesis)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from raess.freshness import SenderClock

steps = st.lists(
    st.tuples(st.floats(0.0, 3.0), st.integers(-5, 400), st.booleans()), min_size=1, max_size=200
)  # (rx advance s, uptime advance ms, restart)


@settings(max_examples=300, deadline=None)
@given(steps)
def test_offset_is_the_minimum_over_the_window_since_the_last_restart(seq: list[tuple[float, int, bool]]) -> None:
    clock = SenderClock(window_s=10.0)
    rx, up = 100.0, 5000
    seen: list[tuple[float, float]] = []
    for d_rx, d_up, restart in seq:
        rx += d_rx
        up = 0 if restart else max(0, up + d_up)
        if clock.latest_uptime_s is not None and up / 1000.0 + 1.0 < clock.latest_uptime_s:
            seen.clear()
        clock.observe(up, rx)
        seen.append((rx, rx - up / 1000.0))
        expected = min(o for t, o in seen if t >= rx - 10.0)
        assert clock.offset == expected
        assert clock.age(up / 1000.0, rx) >= 0.0
