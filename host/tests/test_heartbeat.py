"""raess.heartbeat: the rate comes from the catalogue (DBC GenMsgCycleTime), not from the code."""

from __future__ import annotations

import itertools
import uuid

from raess.bus import Link, open_bus
from raess.heartbeat import Heartbeat
from raess.protocol import load_dbc


def test_the_heartbeat_beats_at_the_catalogue_rate_and_only_when_due() -> None:
    cycle_ms = load_dbc().get_message_by_name("HostHeartbeat").cycle_time
    chan = f"hb-{uuid.uuid4().hex}"
    host, fw = Link(open_bus(f"virtual:{chan}")), Link(open_bus(f"virtual:{chan}"), node="FW")
    beats = Heartbeat(host)
    assert beats.period_s == cycle_ms / 1000.0 == 0.02
    sent = [t / 1000.0 for t in range(0, 1000) if beats.beat(10.0 + t / 1000.0, "HOLD")]  # 1 s in 1 ms steps
    assert len(sent) == 50 and all(abs(b - a - beats.period_s) < 1e-9 for a, b in itertools.pairwise(sent))
    r = fw.poll(1.0)
    assert r is not None and r.name == "HostHeartbeat" and r.signals["HostState"] == "HOLD"
    host.close()
    fw.close()
