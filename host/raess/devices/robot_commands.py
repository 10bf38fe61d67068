"""The robot's commands (ur-rtde's RTDEControlInterface) in a process of their own; the loop posts to it.

Why a process: ur-rtde's ``servoL`` / ``servoStop`` spin, without sleeping, until the
controller reports ready for the next command -- every cycle for up to a controller period, and up to 3 s on
a silent link. On the loop's thread that spin is the loop's time (500 Hz: 5.6-8.4 % deadline misses on the
simulated OR, two cores). On a second Python thread it held the GIL while preempted and stalled the whole
host for 70-120 ms (HOST_LOST in CI). Here the spin runs in a child on the normal scheduler and never
touches the loop's interpreter, as the tracker client already does for ndicapi (:mod:`raess.devices.tracker`).

The parent never blocks: a command is sent when fewer than two are in flight and otherwise kept as the one
pending command, replaced by a newer one (the newest command wins: each servoL or servoStop supersedes
the one before it). The child takes the newest of what has arrived, so a hold posted behind a
spinning servoL is the next command it runs. Each reply says when the command was posted, started and
ended (CLOCK_MONOTONIC is one clock for both processes), so the latency added here is measured, not
assumed. A command that raises, or a child that ends, is an error the loop reads (:attr:`error`): it stops
the robot through the firmware, since it can no longer command it (:mod:`raess.control.loop`).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from raess.realtime import unprivileged_children

MAX_IN_FLIGHT = 2  # the pipe never holds more than this: the parent's send can never block on a full pipe


class RobotCommandError(RuntimeError):
    pass


def ur_rtde_control(host: str) -> Any:
    """The real client (the child's default ``factory``)."""
    import rtde_control

    return rtde_control.RTDEControlInterface(host)


def _run(control: Any, msg: tuple) -> Any:
    kind, args = msg[0], msg[3:]
    if kind == "servoL":
        return control.servoL(*args)
    if kind == "servoStop":
        return control.servoStop(*args)
    raise RobotCommandError(f"unknown robot command {kind!r}")


def _child(conn: Connection, host: str, factory: Callable[[str], Any]) -> None:
    for attempt in (1, 2):
        try:
            control = factory(host)
            break
        except Exception as exc:
            # A restart finds the killed child's script still running: ur-rtde's constructor stops it, then
            # asks the dashboard to stop it too, which fails ("Failed to execute: stop": already stopped,
            # measured on the simulator). A second construction finds nothing running and uploads its own.
            if attempt == 2:
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
                return
    conn.send(("ready",))
    try:
        while True:
            msg = conn.recv()
            while msg[0] != "close" and conn.poll():  # the newest command wins
                msg = conn.recv()
            if msg[0] == "close":
                for f in ("stopScript", "disconnect"):
                    with contextlib.suppress(Exception):
                        getattr(control, f)()
                conn.send(("closed",))
                return
            _, seq, t_post = msg[:3]
            t_start = time.monotonic()
            try:
                result: Any = _run(control, msg)
                kind = "done"
            except Exception as exc:
                result, kind = f"{msg[0]}: {type(exc).__name__}: {exc}", "failed"
            conn.send((kind, seq, t_post, t_start, time.monotonic(), result))
    except (EOFError, OSError):  # the parent went away
        return


@dataclass(frozen=True)
class CommandTiming:
    """One executed command: how long it waited in the pipe (posted -> started) and ran (started -> ended)."""

    kind: str
    wait_s: float
    run_s: float


class CommandProcess:
    """``CommandProcess(host).start()``; :meth:`post` commands, :meth:`service` every cycle (never blocks)."""

    def __init__(self, host: str, factory: Callable[[str], Any] = ur_rtde_control) -> None:
        self.host = host
        self.factory = factory
        self.error: str | None = None
        self.last_result: Any = None  # what the newest completed command returned (says nothing about stops)
        self.timings: deque[CommandTiming] = deque(maxlen=200_000)
        self.replaced = 0  # commands superseded before they ran (pending here, or drained by the child)
        self._seq = 0
        self._in_flight: dict[int, str] = {}  # seq -> kind, sent and not yet answered
        self._pending: tuple | None = None
        self._starting = False  # a restarted child not yet ready (commands wait, the newest pending)
        self.restarts: list[bool] = []  # each restart's outcome (True: a fresh control interface is up)
        self.refused = False  # the newest motion command returned False

    def _spawn(self) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_child, args=(child, self.host, self.factory), daemon=True,
                                 name=f"robot-commands-{self.host}")  # fmt: skip
        with unprivileged_children():  # the spin belongs on the normal scheduler (raess.realtime.normal_priority)
            self._proc.start()
        child.close()

    def start(self, timeout: float = 30.0) -> CommandProcess:
        self._spawn()
        if not self._conn.poll(timeout):
            self._kill()
            raise RobotCommandError(f"the robot command client ({self.host}) did not start within {timeout} s")
        msg = self._conn.recv()
        if msg[0] != "ready":
            self._kill()
            raise RobotCommandError(f"the robot command client ({self.host}) failed to start: {msg[1]}")
        return self

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    # ---- the loop's side (one thread: the loop's, or a procedure's; not thread-safe) ------------------
    def post(self, kind: str, *args: Any) -> None:
        """Send ``kind(*args)`` now, or keep it as the pending command if two are in flight."""
        self._seq += 1
        msg = (kind, self._seq, time.monotonic(), *args)
        if self._pending is not None:
            self.replaced += 1
        self._pending = msg
        self.service()

    @property
    def starting(self) -> bool:
        """A restarted child is not ready yet."""
        return self._starting

    def restart(self) -> None:
        """A fresh child with a fresh control interface, for a cut connection; never blocks (the child gets
        ready while :meth:`service` runs; commands posted meanwhile wait, the newest pending). ur-rtde's own
        ``reconnect`` after a cut returned False once and then hung in its child (measured): a new process is
        the path every start already takes. The old child is killed (it may be stuck in ur-rtde)."""
        self._kill()
        with contextlib.suppress(OSError):
            self._conn.close()
        self._in_flight.clear()
        self.error, self.refused = None, False
        self._spawn()
        self._starting = True

    def service(self) -> None:
        """Take the child's replies; send the pending command once there is room."""
        if self.error is not None and not self._proc.is_alive():
            self._pending = None
            return
        try:
            if self._starting:
                if not self._conn.poll():
                    return
                msg = self._conn.recv()
                self._starting = False
                self.restarts.append(msg[0] == "ready")
                if msg[0] != "ready":
                    self.error = f"the robot command client ({self.host}) failed to restart: {msg[1]}"
                    return
            while self._conn.poll():
                self._reply(self._conn.recv())
            if self._pending is not None and len(self._in_flight) < MAX_IN_FLIGHT:
                msg, self._pending = self._pending, None
                self._conn.send(msg)
                self._in_flight[msg[1]] = msg[0]
        except (EOFError, OSError):
            self.error = self.error or f"the robot command process ended (exit code {self._proc.exitcode})"
            self._pending = None
            if self._starting:  # it died before it was ready
                self._starting = False
                self.restarts.append(False)

    def _reply(self, msg: tuple) -> None:
        kind, seq, t_post, t_start, t_end, result = msg
        answered = [s for s in self._in_flight if s <= seq]  # the child ran seq; the older ones it skipped
        self.replaced += len(answered) - 1
        name = self._in_flight[seq]
        for s in answered:
            del self._in_flight[s]
        self.timings.append(CommandTiming(name, t_start - t_post, t_end - t_start))
        if kind == "done":
            self.refused = result is False  # ur-rtde: False when its script is not running (a cut connection)
        if kind == "failed":
            self.error = str(result)
        else:
            self.error, self.last_result = None, result

    def idle(self) -> bool:
        """Nothing pending or in flight (every command posted so far has been answered), in a live process."""
        self.service()
        return self._pending is None and not self._starting and not self._in_flight and self._proc.is_alive()

    def wait_idle(self, timeout: float) -> bool:
        """Block until every posted command has been answered (for procedures and tests, not the loop)."""
        end = time.monotonic() + timeout
        while not self.idle():
            if time.monotonic() > end or (self.error is not None and not self._proc.is_alive()):
                return False
            time.sleep(0.0005)
        return True

    def close(self, timeout: float = 5.0) -> None:
        """Stop the robot's script and disconnect (after a command still spinning, up to ur-rtde's 3 s)."""
        with contextlib.suppress(EOFError, OSError):
            self._conn.send(("close",))
            end = time.monotonic() + timeout
            while time.monotonic() < end and self._conn.poll(max(0.0, end - time.monotonic())):
                if self._conn.recv()[0] == "closed":
                    break
        self._proc.join(1.0)
        self._kill()

    def _kill(self) -> None:
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
