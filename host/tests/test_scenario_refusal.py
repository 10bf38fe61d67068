"""A scenario whose system stopped while the host prepared ends there with the reason, recorded
(raess.scenarios.runner.refuse_if_stopped): no stop is cleared on the operator's behalf, and a report of a
run that never moved would read as a result (CI: fixture-position "samples 0" after a HOST_LOST)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from raess.scenarios.runner import StoppedBeforeExecution, refuse_if_stopped

pytestmark = pytest.mark.timeout(30)


class Runtime:
    def __init__(self, mode: str) -> None:
        self.loop = SimpleNamespace(mode=SimpleNamespace(value=mode), reason="firmware stop: HOST_LOST")
        self.link = SimpleNamespace(latest=lambda name: SimpleNamespace(signals={"Reason": "HOST_LOST"}))
        self.ran: list[float] = []

    def run(self, seconds: float) -> None:
        self.ran.append(seconds)


class Events:
    def __init__(self) -> None:
        self.events: list[tuple[str, dict[str, Any]]] = []
        self.dir = Path("/nonexistent-session")  # no bus log: "no heartbeat recorded"

    def event(self, kind: str, **fields: Any) -> None:
        self.events.append((kind, fields))


def test_a_stop_latched_while_preparing_refuses_the_run_with_its_reason_and_records_it() -> None:
    rt, session, said = Runtime("STOPPED"), Events(), []
    with pytest.raises(
        StoppedBeforeExecution,
        match=r"stopped before execution \(firmware stop: HOST_LOST, HOST_LOST; no heartbeat recorded\)",
    ):
        refuse_if_stopped(rt, session, said.append)  # type: ignore[arg-type]
    assert rt.ran, "the loop ran first: the firmware's state is read fresh"
    assert session.events == [("refused", {"before": "execution", "reason": "HOST_LOST",
                                           "text": "firmware stop: HOST_LOST"})]  # fmt: skip
    assert said and "not executing" in said[0]


def test_a_system_that_is_not_stopped_goes_on() -> None:
    rt, session = Runtime("HOLD"), Events()
    refuse_if_stopped(rt, session, print)  # type: ignore[arg-type]
    assert session.events == []
