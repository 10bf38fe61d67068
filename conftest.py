"""Repository-wide pytest rules.

Under CI=true a skipped test is a failure: a suite that cannot find AF_CAN, the VM, avr-gcc or simavr must
fail loudly rather than pass by skipping (developers' guide, CI rules).
"""

from __future__ import annotations

import os

import pytest


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if os.environ.get("CI") != "true":
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = len(reporter.stats.get("skipped", [])) if reporter else 0
    if skipped:
        if reporter:
            reporter.write_line(f"CI=true: {skipped} test(s) skipped; a skip is a failure in CI", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(autouse=True)
def _scheduling_kept() -> object:
    """A test that runs host code real-time (``HostRuntime.run`` switches its caller to SCHED_FIFO) gives the
    test process its policy back: otherwise every later test, and every process it starts, would run
    real-time, and CPU-bound work at SCHED_FIFO stalls the firmware and world loops (raess.realtime)."""
    from raess.realtime import scheduling_restored

    with scheduling_restored():
        yield
