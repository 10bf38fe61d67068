"""GC pauses and the real-time loop (raess.gc_pauses): what exists before the loop is frozen, so a collection
inside it walks only the loop's own objects; the collections that do take long are measured."""

from __future__ import annotations

import gc
from pathlib import Path

import pytest
from raess.gc_pauses import PauseMeter, freeze_for_realtime

pytestmark = pytest.mark.timeout(60)


def test_after_freezing_a_collection_no_longer_walks_the_set_up() -> None:
    heap = [[i, str(i)] for i in range(100_000)]  # the set-up: registration, plans, a test session ...
    probe = heap[-1]
    try:
        freeze_for_realtime()
        assert gc.get_freeze_count() >= len(heap)
        walked = {id(o) for o in gc.get_objects()}  # what the collector's generations hold (not the frozen)
        assert id(probe) not in walked and id(heap) not in walked
        new = [0]  # ... while what the loop allocates afterwards is collected as usual
        assert any(o is new for o in gc.get_objects(generation=0))
    finally:
        gc.unfreeze()


def test_the_meter_reports_each_collection_over_its_threshold() -> None:
    meter = PauseMeter(threshold_s=0.0)
    try:
        gc.collect(0)
        gc.collect(2)
        gens = [g for g, _ in meter.take()]
        assert 0 in gens and 2 in gens
        assert meter.take() == []
    finally:
        meter.close()
    gc.collect()
    assert meter.take() == []  # closed: no longer called


def test_a_host_freezes_the_heap_before_its_procedures(monkeypatch: pytest.MonkeyPatch) -> None:
    """prepare_host: the set-up so far (in a test process, hundreds of tests' objects) is frozen before the
    procedures carry the heartbeat -- a full collection over it stopped the host for 185-356 ms in CI."""
    from raess.realtime import scheduling_restored
    from raess.scenarios import runner

    class Opened(Exception):
        pass

    def devices_open(*_: object) -> None:
        raise Opened  # the procedures would start here

    class Events:
        dir = Path("unused")

        def event(self, *_: object, **__: object) -> None:
            pass

    monkeypatch.setattr(runner.Devices, "open", devices_open)
    monkeypatch.setattr(runner, "make_roms", lambda *_: [])
    heap = [[i] for i in range(50_000)]
    try:
        with scheduling_restored(), pytest.raises(Opened):
            runner.prepare_host({"tracker": {"tools": []}}, {}, Events(), None, True)  # type: ignore[arg-type]
        walked = {id(o) for o in gc.get_objects()}
        assert id(heap) not in walked and id(heap[-1]) not in walked
    finally:
        gc.unfreeze()


def test_the_collections_while_a_host_prepared_are_recorded_when_its_loop_first_runs() -> None:
    from raess.control.runtime import HostRuntime

    class Runtime:
        def __init__(self) -> None:
            self.preparation_pauses: PauseMeter | None = PauseMeter(threshold_s=0.0)
            self.events: list[tuple[str, str]] = []

        def event(self, kind: str, text: str) -> None:
            self.events.append((kind, text))

    rt = Runtime()
    meter = rt.preparation_pauses
    assert meter is not None
    gc.collect(2)  # a collection while the host prepares
    HostRuntime._record_preparation_pauses(rt)  # type: ignore[arg-type]
    assert rt.events and all(k == "gc_pause" and text.endswith("before the loop") for k, text in rt.events)
    assert rt.preparation_pauses is None
    gc.collect()
    assert meter.take() == []  # closed with the record: the loop's own meter takes over
