"""Session directories: everything on the bus and every event, recorded as it happens.

``sessions/<UTC time>/bus.log`` is a candump log written by python-can's ``CanutilsLogWriter``;
``events.jsonl`` holds one JSON object per line. Both are line-buffered, so a crash loses at most the
line being written (docs/architecture.md, "Data that must never be lost").
"""

from __future__ import annotations

import json
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Self

import can


class Session:
    def __init__(self, directory: Path) -> None:
        self.dir = directory
        self.dir.mkdir(parents=True, exist_ok=True)
        self._bus_file = open(self.dir / "bus.log", "a", buffering=1)  # noqa: SIM115 (kept open for the session)
        self._bus_writer = can.CanutilsLogWriter(self._bus_file, channel="raess")
        self._events = open(self.dir / "events.jsonl", "a", buffering=1)  # noqa: SIM115

    @classmethod
    def create(cls, root: str | Path = "sessions", name: str | None = None) -> Session:
        stamp = name or datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
        return cls(Path(root) / stamp)

    def record_frame(self, msg: can.Message) -> None:
        self._bus_writer.on_message_received(msg)

    def event(self, kind: str, **fields: Any) -> None:
        rec = {"t": time.time(), "mono": time.monotonic(), "kind": kind, **fields}
        self._events.write(json.dumps(rec, default=str) + "\n")

    def close(self) -> None:
        """Flush and close the logs; calling it again does nothing."""
        if self._events.closed:
            return
        self._bus_writer.stop()
        for f in (self._bus_file, self._events):
            if not f.closed:
                f.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
