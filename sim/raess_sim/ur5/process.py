"""Run a :class:`UR5Sim` in a child process and drive it over a pipe.

Needed wherever an ur-rtde client lives in the same program as the simulator (tests, tools): ur-rtde's
``RTDEReceiveInterface`` / ``RTDEControlInterface`` constructors are bound without releasing the GIL
(pybind11 ``py::init`` without ``gil_scoped_release``), so while one waits for the simulator's replies no
simulator thread of the same interpreter can run: a deadlock. Their methods do release it.

The child also offers a *permit feeder*: a thread that asserts the run permit at a fixed period like the
world's sim-I/O link does, so that a stale permit can be produced by stopping the feed.
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing as mp
import threading
import time
from multiprocessing.connection import Connection
from typing import Any, Self

from raess.realtime import unprivileged_children

from raess_sim.ur5.sim import UR5Sim


class SimProcessError(RuntimeError):
    pass


def _child(conn: Connection, host: str, version: str, kwargs: dict[str, Any]) -> None:
    try:
        sim = UR5Sim(host, version, **kwargs).start()
    except Exception as exc:
        conn.send(("error", repr(exc)))
        return
    feed_stop = threading.Event()
    feed_thread: threading.Thread | None = None

    def feed(value: bool, period: float, stop: threading.Event) -> None:
        while not stop.wait(period):
            sim.set_safeguard_permit(value)

    gc.collect()
    gc.freeze()  # keep the start-up objects out of later collections (shorter GC pauses)
    conn.send(("ok", None))
    try:
        while True:
            try:
                if not conn.poll(0.5):
                    continue
                name, args = conn.recv()
            except (EOFError, OSError):
                break  # the parent is gone
            if name == "__stop__":
                break
            try:
                if name == "__feed__":
                    feed_stop.set()
                    if feed_thread is not None:
                        feed_thread.join()
                    feed_stop = threading.Event()
                    value, period = args
                    if value is not None:
                        sim.set_safeguard_permit(value)
                        feed_thread = threading.Thread(target=feed, args=(value, period, feed_stop), daemon=True)
                        feed_thread.start()
                    result: Any = None
                else:
                    attr = getattr(sim, name)
                    result = attr(*args) if callable(attr) else attr
                conn.send(("ok", result))
            except Exception as exc:
                conn.send(("error", repr(exc)))
    finally:
        feed_stop.set()
        sim.stop()
        with contextlib.suppress(OSError):
            conn.send(("ok", "stopped"))


class UR5SimProcess:
    """``UR5Sim(host, version, **kwargs)`` in a spawned child; method calls go through :meth:`call`."""

    def __init__(self, host: str = "127.0.0.2", version: str = "3.15", **kwargs: Any) -> None:
        self.host, self.version, self.kwargs = host, version, kwargs
        self._conn: Connection | None = None
        self._proc: mp.process.BaseProcess | None = None
        self._lock = threading.Lock()

    def start(self, timeout: float = 30.0) -> UR5SimProcess:
        ctx = mp.get_context("spawn")
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_child, args=(child, self.host, self.version, self.kwargs), daemon=True)
        with unprivileged_children():  # the simulator's imports are batch work, whatever the caller runs at
            self._proc.start()
        child.close()
        self._conn = parent
        if not parent.poll(timeout):
            self.stop()
            raise SimProcessError("simulator process did not start")
        status, detail = parent.recv()
        if status != "ok":
            self.stop()
            raise SimProcessError(detail)
        return self

    def call(self, name: str, *args: Any, timeout: float = 10.0) -> Any:
        with self._lock:
            if self._conn is None:
                raise SimProcessError("not running")
            self._conn.send((name, args))
            if not self._conn.poll(timeout):
                raise SimProcessError(f"{name}: no answer")
            status, result = self._conn.recv()
        if status != "ok":
            raise SimProcessError(result)
        return result

    def feed_permit(self, value: bool | None, period: float = 0.005) -> None:
        """Assert ``value`` every ``period`` s in the child; None stops feeding (the permit goes stale)."""
        self.call("__feed__", value, period)

    def stop(self, timeout: float = 10.0) -> None:
        if self._conn is not None:
            try:
                with self._lock:
                    self._conn.send(("__stop__", ()))
                    deadline = time.monotonic() + timeout
                    while self._conn.poll(max(0.0, deadline - time.monotonic())):
                        if self._conn.recv() == ("ok", "stopped"):
                            break
            except (EOFError, OSError):
                pass
            self._conn.close()
            self._conn = None
        if self._proc is not None:
            self._proc.join(timeout)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
            self._proc = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
