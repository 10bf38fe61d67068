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
