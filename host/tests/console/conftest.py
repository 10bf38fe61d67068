"""Fixtures for the console tests: the configuration, a fake host on a real operator socket, a driver.

``drive(app, body)`` runs ``body(pilot)`` in Textual's headless driver at 160x50 (after the first status,
unless ``wait_status=False``) and saves an SVG screenshot of the final screen to a per-run temp dir.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import tempfile
import time
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from raess.config import Config, load_config
from raess.console.app import ConsoleApp
from raess.console.demo import FakeHost, sample_status
from textual.pilot import Pilot

Body = Callable[[Pilot[Any]], Awaitable[None]]


@pytest.fixture(scope="session")
def cfg() -> Config:
    return load_config()


@pytest.fixture(scope="session")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("console-screenshots")


@pytest.fixture
def sock_dir() -> Iterator[str]:
    # short, so the Unix socket path stays under the 108-byte limit whatever the test's name
    d = tempfile.mkdtemp(prefix="rc-")
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def host(cfg: Config, sock_dir: str) -> Iterator[FakeHost]:
    h = FakeHost(os.path.join(sock_dir, "op.sock"), sample_status(cfg), cfg)
    yield h
    h.close()


@pytest.fixture
def app(host: FakeHost, cfg: Config) -> ConsoleApp:
    return ConsoleApp(host.sock.path, config=cfg)


async def _until(pilot: Pilot[Any], cond: Callable[[], object], what: str, timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        await pilot.pause(0.02)


@pytest.fixture
def until() -> Callable[..., Awaitable[None]]:
    """``await until(pilot, cond, what, timeout_s=3.0)``: pause the app until ``cond()`` or fail."""
    return _until


@pytest.fixture
def drive(shots: Path, request: pytest.FixtureRequest) -> Callable[..., None]:
    def run(app: ConsoleApp, body: Body, wait_status: bool = True) -> None:
        async def main() -> None:
            async with app.run_test(size=(160, 50)) as pilot:
                try:
                    if wait_status:
                        await _until(pilot, lambda: app.status is not None, "the first status")
                    await body(pilot)
                finally:
                    await pilot.pause(0.05)
                    app.save_screenshot(f"{request.node.name}.svg", str(shots))

        asyncio.run(main())

    return run
