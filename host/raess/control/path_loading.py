"""The operator's ``load_path`` / ``unload_path`` on the host (planned-path execution).

A request starts :func:`raess.procedures.planned_path.prepare_path` in a child process at normal priority
(reading the CT and computing its clearance takes seconds; in a thread of the host its numpy/scipy work
held the GIL and starved the loop's heartbeat for 228 ms under load, past the firmware's host timeout), a
host thread only waits for it. The
result is installed between cycles, on the loop's thread: the CT fixture joins the fixture set (the
allowed speed is the minimum over all fixtures) and a :class:`raess.control.path_follow.PathFollower`
replaces the instrument-following policy until ``unload_path``. Every refusal is answered with its reason
and changes nothing: the robot does not move. A path is only installed while the left pedal is released
(so it never starts moving the moment it is loaded); the operator then holds the pedal to execute.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from raess.control.modes import Mode
from raess.control.path_follow import PathFollower
from raess.procedures.planned_path import PathLoadError, PreparedPath, approach_clearance, prepare_path, read_plan
from raess.realtime import normal_scheduling

if TYPE_CHECKING:
    from raess.control.runtime import HostRuntime

Reply = Callable[[dict[str, Any]], None]
PREPARE_TIMEOUT_S = 300.0


def _lower_priority() -> None:
    """The preparing child yields to everything interactive (its policy is already SCHED_OTHER: it inherits
    it from the thread that starts it, see :func:`raess.realtime.normal_scheduling`)."""
    with contextlib.suppress(OSError):
        os.nice(10)


def _prepare(file: str, config_source: str | None, T: np.ndarray | None, reg_file: str | None) -> PreparedPath:
    from raess.config import load_config

    return prepare_path(file, load_config(config_source), procedure_T=T, registration_file=reg_file)


@dataclass
class _Job:
    file: str
    reply: Reply
    thread: threading.Thread
    result: PreparedPath | None = None
    error: str | None = None


class PathExecution:
    def __init__(self, runtime: HostRuntime) -> None:
        self.rt = runtime
        self.ct_registration: np.ndarray | None = None  # CT -> robot, from the fiducial registration
        self.prepared: PreparedPath | None = None
        self.follower: PathFollower | None = None
        self._previous_policy: Any = None
        self._job: _Job | None = None
        self._done_reported = False

    # ---- commands (loop thread) ----------------------------------------------------------------
    def request(self, cmd: dict[str, Any], reply: Reply) -> None:
        file = cmd.get("file")
        if not isinstance(file, str) or not file:
            reply({"ok": False, "reply": "load_path: give the path file (the path.json of `raess plan`)"})
            return
        if self._job is not None:
            reply({"ok": False, "reply": f"load_path: still loading {self._job.file}"})
            return
        try:
            read_plan(file)  # the quick checks (readable, a plan record) without starting a process
        except PathLoadError as exc:
            self._refuse(_Job(file, reply, threading.current_thread()), str(exc))
            return
        reg_file = cmd.get("registration")
        T = None if self.ct_registration is None else self.ct_registration.copy()

        source = str(getattr(self.rt.cfg, "source", "")) or None

        def work(job: _Job) -> None:
            # this thread and the child it spawns run on the normal scheduler: a CPU-bound child started
            # under SCHED_FIFO stalled every real-time task (raess.realtime), the host loop with them
            normal_scheduling()
            try:
                ctx = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(1, mp_context=ctx, initializer=_lower_priority) as pool:
                    job.result = pool.submit(_prepare, file, source, T, reg_file).result(timeout=PREPARE_TIMEOUT_S)
            except PathLoadError as exc:
                job.error = str(exc)
            except Exception as exc:  # a bug must not kill the loop, and must be answered
                job.error = f"{file}: cannot prepare the path ({exc.__class__.__name__}: {exc})"

        job = _Job(file, reply, threading.Thread(target=lambda: work(job), name="load-path", daemon=True))
        self._job = job
        job.thread.start()

    def unload(self, reply: Reply) -> None:
        if self.follower is None:
            reply({"ok": False, "reply": "no path loaded"})
            return
        self._uninstall()
        self.rt.event("path", "path unloaded; following the instrument again")
        reply({"ok": True, "reply": "path unloaded; the left pedal follows the instrument again"})

    # ---- between cycles (loop thread) --------------------------------------------------------------
    def poll(self) -> None:
        job = self._job
        if job is not None and not job.thread.is_alive():
            self._job = None
            if job.error is not None:
                self._refuse(job, job.error)
            else:
                assert job.result is not None
                self._install(job, job.result)
        f = self.follower
        if f is not None and f.done and not self._done_reported:
            self._done_reported = True
            self.rt.session.event("path_complete", progress_mm=f.status()["progress_mm"])
            self.rt.event("path", "planned path complete: holding at the target")

    def _refuse(self, job: _Job, why: str) -> None:
        self.rt.session.event("path_refused", file=job.file, reason=why)
        self.rt.event("path", f"refused: {why}")
        job.reply({"ok": False, "reply": f"path refused: {why}"})

    def _install(self, job: _Job, prep: PreparedPath) -> None:
        loop = self.rt.loop
        if loop.mode in (Mode.FOLLOW, Mode.CLEANING):
            self._refuse(job, f"the robot is moving ({loop.mode.value}): release the left pedal, then load the path")
            return
        robot = self.rt.robot.read()
        tip = robot.tcp_mm
        c = approach_clearance(prep.ct_fixture, tip, prep.path_robot_mm[0])
        if c < prep.scope_radius_mm:
            why = (f"the straight approach from the tip {tip.round(1).tolist()} mm to the path's start passes "
                   f"{c:.2f} mm from tissue (< scope radius {prep.scope_radius_mm:.2f} mm)")  # fmt: skip
            self._refuse(job, why)
            return
        follower = PathFollower.with_approach(tip, prep.path_robot_mm, prep.speed_mm_s, loop.period)
        if self.follower is not None:
            self._uninstall()
        fs = self.rt.fixtures.fixtures
        fs[:] = [f for f in fs if getattr(f, "name", None) != "ct"] + [prep.ct_fixture]
        self._previous_policy = loop.policy
        loop.policy = follower
        self.prepared, self.follower, self._done_reported = prep, follower, False
        self.rt.session.event(
            "path_loaded", file=job.file, plan_points=len(prep.path_robot_mm), plan_length_mm=prep.plan.length_mm,
            min_clearance_mm=prep.min_clearance_mm, scope_radius_mm=prep.scope_radius_mm, speed_mm_s=prep.speed_mm_s,
            registration=prep.registration_source, T_robot_ct=prep.T_robot_ct.tolist(), approach_from_mm=tip.tolist(),
            approach_mm=follower.approach_mm,
        )  # fmt: skip
        self.rt.event("path", prep.describe())
        job.reply({"ok": True, "reply": prep.describe()})

    def _uninstall(self) -> None:
        loop = self.rt.loop
        if self._previous_policy is not None:
            loop.policy = self._previous_policy
        fs = self.rt.fixtures.fixtures
        fs[:] = [f for f in fs if f is not getattr(self.prepared, "ct_fixture", None)]
        self.prepared = self.follower = self._previous_policy = None

    def status(self) -> dict[str, Any] | None:
        if self.follower is None:
            return {"loading": self._job.file} if self._job is not None else None
        return {"file": self.prepared.plan.source.name if self.prepared else "", **self.follower.status()}
