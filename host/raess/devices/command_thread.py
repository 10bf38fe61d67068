"""Robot commands on a thread of their own: the control loop never waits on ur-rtde longer than it chooses.

ur-rtde's commands (``servoL``, ``servoStop``, ``stopL``) spin, without sleeping, until the controller reports
that it is ready for the next command (``RTDEControlInterface::sendCommand``, up to its 3 s ready timeout).
Called from the control loop, that spin

* stops the loop -- heartbeat, bus, decisions -- for up to 3 s when the RTDE link is lost in the middle of a
  command: in a CI run the ``servoStop`` for "robot state stale" never returned and the firmware, hearing no
  heartbeat, stopped with HOST_LOST 100 ms later, although only the robot link was lost;
* starves the controller it waits for when both share a machine: at SCHED_FIFO the spin owns its core;
  measured on the simulated OR at 500 Hz as ``servoL`` calls of 20-127 ms and a HOST_LOST.

So the loop posts each command to a one-slot mailbox (the latest command replaces one that has not started:
a servo target is only worth its newest value) and waits for it at most as long as it chooses -- for servoL
not at all: the call and its hand-over then overlap the loop's sleep (``raess bench loop`` at 500 Hz:
deadline misses 8-10 % waiting for it, 0.9-2.9 % posting it). The thread that runs the commands is on the
normal scheduler. An error of a command nobody waited for is kept in :attr:`CommandThread.last_error`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from raess.realtime import normal_scheduling


class CommandThread:
    def __init__(self, name: str = "robot-commands") -> None:
        self._cv = threading.Condition()
        self._job: tuple[int, Callable[[], Any]] | None = None
        self._posted = 0
        self._finished = 0  # the ticket of the last command that ran
        self._result: Any = None
        self._started: float | None = None  # monotonic start of the running command
        self._closed = False
        self.replaced = 0  # commands replaced by a newer one before they started
        self.errors = 0
        self.last_error: str | None = None  # the newest command error, for the loop's record
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        normal_scheduling()  # never spin at the loop's real-time priority (module docstring)
        while True:
            with self._cv:
                while self._job is None and not self._closed:
                    self._cv.wait()
                if self._job is None:
                    return
                (ticket, fn), self._job = self._job, None
                self._started = time.monotonic()
            try:
                result: Any = fn()
            except Exception as exc:  # handed to the caller if it waits for it, and kept for the record
                result = exc
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
            with self._cv:
                self._finished, self._result, self._started = ticket, result, None
                self._cv.notify_all()

    def call(self, fn: Callable[[], Any], wait_s: float) -> tuple[bool, Any]:
        """Run ``fn`` on the command thread: ``(True, result)`` if it ran within ``wait_s``, else ``(False,
        None)`` and it runs once the thread is free, unless a newer command replaces it first (``wait_s`` 0:
        post it and return at once). An exception from ``fn`` is raised here when it ran in time."""
        with self._cv:
            if self._closed:
                raise RuntimeError("robot command thread: closed")
            if self._job is not None:
                self.replaced += 1
            self._posted += 1
            ticket = self._posted
            self._job = (ticket, fn)
            self._cv.notify_all()
            if wait_s <= 0:
                return False, None
            if not self._cv.wait_for(lambda: self._finished >= ticket, wait_s):
                return False, None
            result = self._result
        if isinstance(result, Exception):
            raise result
        return True, result

    def busy_s(self, now: float | None = None) -> float:
        """How long the running command has run so far (0 when the thread is idle)."""
        started = self._started
        return 0.0 if started is None else max(0.0, (time.monotonic() if now is None else now) - started)

    def close(self, wait_s: float = 5.0) -> None:
        """Run what was posted, then stop (waiting at most ``wait_s`` for a command still spinning)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(wait_s)
