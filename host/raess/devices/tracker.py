"""The NDI tracker client, in its own process (ndicapi holds the GIL during its calls).

The child runs scikit-surgerynditracker's ``NDITracker`` (the real client, unchanged), polls frames and
sends each new one (by frame number) to the parent through a pipe. Freshness is judged from the
tracker's own clock — its frame counter runs at 60 Hz (NDI API guide: "use the frame number, and not the
host computer clock") — with the same sender-clock model as the bus (:mod:`raess.freshness`).

A lost tracker (the child reports an error, ends, or sends no frame for ``stall_s``) is an error at once
(every pose stale: the loop holds), and the client reconnects by itself every ``reconnect_after_s``: a new
child is started off the loop's thread and swapped in only once it reports ready. Poses from before the
loss are dropped and the tracker's clock is learnt anew (a reset device restarts its frame counter, which
would make an old frame number look current).

Known client bug worked around here: with three rigid bodies visible, ndicapi decodes the binary BX reply
as UTF-8 and raises ``UnicodeDecodeError`` (PlusToolkit/ndicapi#46), so the client is switched to the
text TX reply (``force_tx``, the default).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from raess.freshness import SenderClock
from raess.realtime import normal_scheduling, unprivileged_children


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
    stall_s: float = 1.0  # no frame this long from a running child: the tracker is lost
    reconnect_after_s: float = 2.0  # a lost tracker is reconnected this often, until it answers
    error: str | None = None
    capture: str | None = None
    reconnects: int = 0
    _latest: dict[str, tuple[np.ndarray, int, float]] = field(default_factory=dict)
    _sender: SenderClock = field(default_factory=SenderClock)
    _last_frame: int | None = None
    _last_rx: float | None = None
    _failed_at: float = 0.0
    _pending: tuple[Connection, Any] | None = None  # a reconnecting child, until it reports
    _spawning: threading.Thread | None = None

    def _spawn(self) -> tuple[Connection, Any]:
        ctx = mp.get_context("spawn")
        conn, child = ctx.Pipe()
        proc = ctx.Process(
            target=_child, args=(child, self.config, self.tool_names, self.force_tx, self.poll_period_s), daemon=True
        )
        with unprivileged_children():  # it imports numpy and ndicapi: never at the loop's real-time priority
            proc.start()
        child.close()
        return conn, proc

    def start(self, timeout: float = 30.0) -> TrackerClient:
        self._conn, self._proc = self._spawn()
        if not self._conn.poll(timeout):
            self.stop()
            raise TrackerError(f"tracker did not start within {timeout} s ({self.config.get('serial port')})")
        kind, detail = self._conn.recv()
        if kind != "ready":
            self.stop()
            raise TrackerError(f"tracker failed to start: {detail}")
        self.capture = detail
        self._last_rx = self.clock()
        return self

    def poll(self) -> list[TrackerFrame]:
        """Frames that arrived since the last call (never blocks); supervises and reconnects the tracker."""
        out: list[TrackerFrame] = []
        if self.error is None:
            try:
                while self._conn.poll():
                    msg = self._conn.recv()
                    if msg[0] == "error":
                        self._lost(msg[1])
                        break
                    _, frame, poses, quality = msg
                    now = self.clock()
                    self._sender.observe(round(frame * 1000 / self.frame_rate_hz), now)
                    self._last_frame, self._last_rx = frame, now
                    for name, pose in poses.items():
                        if pose is not None:
                            self._latest[name] = (pose, frame, now)
                    out.append(TrackerFrame(frame, now, poses, quality))
            except (EOFError, OSError):
                self._lost("tracker process ended")
            now = self.clock()
            if self.error is None and self._last_rx is not None and now - self._last_rx > self.stall_s:
                self._lost(f"no tracker frame for {now - self._last_rx:.1f} s")
        else:
            self._reconnect()
        return out

    def _lost(self, why: str) -> None:
        self.error = why
        self._failed_at = self.clock()
        proc = getattr(self, "_proc", None)
        if proc is not None and proc.is_alive():
            proc.kill()  # a hung child (a silent device) would never end by itself; reaped on reconnect

    def _reconnect(self) -> None:
        if self._pending is not None:
            conn, proc = self._pending
            try:
                if not conn.poll():
                    if proc.is_alive():
                        return
                    raise EOFError
                kind, detail = conn.recv()
            except (EOFError, OSError):
                kind, detail = "error", "tracker process ended while connecting"
            self._pending = None
            if kind != "ready":
                self.error, self._failed_at = f"reconnect failed: {detail}", self.clock()
                with contextlib.suppress(Exception):
                    proc.kill()
                return
            self._conn, self._proc = conn, proc
            self._latest.clear()  # poses from before the loss are not current, whatever their frame numbers
            self._sender = SenderClock()
            self._last_frame, self._last_rx = None, self.clock()
            self.capture, self.error = detail, None
            self.reconnects += 1
            return
        if self._spawning is not None:
            if self._spawning.is_alive():
                return
            self._spawning = None
            return
        if self.clock() - self._failed_at < self.reconnect_after_s:
            return

        def spawn() -> None:  # off the loop's thread: starting a process costs milliseconds
            normal_scheduling()  # this thread inherited the loop's SCHED_FIFO
            old = getattr(self, "_proc", None)
            if old is not None:
                old.join(1.0)
            self._pending = self._spawn()

        self._failed_at = self.clock()  # the next attempt, if this one fails to spawn at all
        self._spawning = threading.Thread(target=spawn, daemon=True, name="tracker-reconnect")
        self._spawning.start()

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
        if self._spawning is not None:
            self._spawning.join(5)
        if self._pending is not None:
            with contextlib.suppress(Exception):
                self._pending[1].kill()
                self._pending[1].join(5)
            self._pending = None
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
