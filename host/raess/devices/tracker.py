"""The NDI tracker client, in its own process (ndicapi holds the GIL during its calls).

The child runs scikit-surgerynditracker's ``NDITracker`` (the real client, unchanged), polls frames and
sends each new one (by frame number) to the parent through a pipe. Freshness is judged from the
tracker's own clock — its frame counter runs at 60 Hz (NDI API guide: "use the frame number, and not the
host computer clock") — with the same sender-clock model as the bus (:mod:`raess.freshness`).

Known client bug worked around here: with three rigid bodies visible, ndicapi decodes the binary BX reply
as UTF-8 and raises ``UnicodeDecodeError`` (PlusToolkit/ndicapi#46), so the client is switched to the
text TX reply (``force_tx``, the default).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from raess.freshness import SenderClock
from raess.realtime import unprivileged_children


@dataclass(frozen=True)
class TrackerFrame:
    frame: int  # the tracker's frame number (60 Hz counter)
    rx_time: float  # host monotonic time at receipt in the parent
    poses: dict[str, np.ndarray | None]  # tool name -> 4x4 (mm) or None when missing
    quality: dict[str, float]


class TrackerError(RuntimeError):
    pass


def _child(conn: Connection, config: dict[str, Any], names: list[str], force_tx: bool, period: float) -> None:
    try:
        import ndicapy
        from sksurgerynditracker.nditracker import NDITracker

        tracker = NDITracker(config)
        if force_tx:
            tracker._get_frame = ndicapy.ndiGetTXFrame
            tracker._get_transform = ndicapy.ndiGetTXTransform
            tracker._capture_string = "TX:0801"
        tracker.start_tracking()
        conn.send(("ready", tracker._capture_string))
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    last = None
    try:
        while not conn.poll():
            _ports, _stamps, frames, tracking, quality = tracker.get_frame()
            frame = int(max(frames)) if len(frames) else 0
            if frame != last:
                last = frame
                poses = {
                    n: (None if np.isnan(m).any() else np.asarray(m)) for n, m in zip(names, tracking, strict=False)
                }
                conn.send(("frame", frame, poses, {n: float(q) for n, q in zip(names, quality, strict=False)}))
            time.sleep(period)
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        try:
            tracker.stop_tracking()
            tracker.close()
        except Exception:
            pass


@dataclass
class TrackerClient:
    """``TrackerClient(config, tool_names).start()``; then :meth:`poll` in the control loop."""

    config: dict[str, Any]
    tool_names: list[str]
    force_tx: bool = True
    poll_period_s: float = 1 / 120
    frame_rate_hz: float = 60.0
    clock: Any = time.monotonic
    error: str | None = None
    capture: str | None = None
    _latest: dict[str, tuple[np.ndarray, int, float]] = field(default_factory=dict)
    _sender: SenderClock = field(default_factory=SenderClock)
    _last_frame: int | None = None

    def start(self, timeout: float = 30.0) -> TrackerClient:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_child, args=(child, self.config, self.tool_names, self.force_tx, self.poll_period_s), daemon=True
        )
        with unprivileged_children():  # it imports numpy and ndicapi: never at the loop's real-time priority
            self._proc.start()
        child.close()
        if not self._conn.poll(timeout):
            self.stop()
            raise TrackerError(f"tracker did not start within {timeout} s ({self.config.get('serial port')})")
        kind, detail = self._conn.recv()
        if kind != "ready":
            self.stop()
            raise TrackerError(f"tracker failed to start: {detail}")
        self.capture = detail
        return self

    def poll(self) -> list[TrackerFrame]:
        """Frames that arrived since the last call (never blocks)."""
        out: list[TrackerFrame] = []
        try:
            while self._conn.poll():
                msg = self._conn.recv()
                if msg[0] == "error":
                    self.error = msg[1]
                    continue
                _, frame, poses, quality = msg
                now = self.clock()
                self._sender.observe(round(frame * 1000 / self.frame_rate_hz), now)
                self._last_frame = frame
                for name, pose in poses.items():
                    if pose is not None:
                        self._latest[name] = (pose, frame, now)
                out.append(TrackerFrame(frame, now, poses, quality))
        except (EOFError, OSError):
            self.error = self.error or "tracker process ended"
        return out

    def latest(self, name: str) -> tuple[np.ndarray, int] | None:
        got = self._latest.get(name)
        return None if got is None else (got[0], got[1])

    def age(self, name: str, now: float | None = None) -> float:
        """Age (s, tracker clock) of the newest valid pose of ``name``; infinite if none."""
        got = self._latest.get(name)
        if got is None:
            return float("inf")
        return self._sender.age(got[1] / self.frame_rate_hz, self.clock() if now is None else now)

    def is_fresh(self, name: str, timeout_s: float, now: float | None = None) -> bool:
        return self.error is None and self.age(name, now) <= timeout_s

    def stop(self) -> None:
        conn = getattr(self, "_conn", None)
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.send("stop")
        proc = getattr(self, "_proc", None)
        if proc is not None:
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join()
