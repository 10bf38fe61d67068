"""The simulated UR5 as one object: controller model, RTDE / dashboard / script servers, ground truth.

``UR5Sim(host, version)`` with ``start()`` runs its own controller thread at the cycle rate (125 Hz for
CB3 3.15, 500 Hz for e-Series 5.11); ``start(threaded=False)`` leaves the clock to the caller, who then
calls :meth:`UR5Sim.step` (the world does, from its real-time loop: raess_sim.world.runner). The world
feeds the firmware's run permit with :meth:`UR5Sim.set_safeguard_permit` (low or older than
``permit_timeout_s`` -> safeguard stop).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

from raess_sim.ur5.controller import HOME_Q, Event, StopDecelerations, URController
from raess_sim.ur5.dashboard import DASHBOARD_PORT, DashboardServer
from raess_sim.ur5.kinematics import Vec
from raess_sim.ur5.recorder import Recorder
from raess_sim.ur5.rtde_server import RTDE_PORT, RTDEServer
from raess_sim.ur5.script_server import SCRIPT_PORT, ScriptServer

log = logging.getLogger(__name__)

#: Reported controller versions (major, minor, bugfix, build) for the two supported generations.
VERSIONS: dict[str, tuple[int, int, int, int]] = {
    "3.15": (3, 15, 7, 106331),
    "5.11": (5, 11, 1, 108318),
}


class UR5Sim:
    def __init__(
        self,
        host: str = "127.0.0.2",
        version: str = "3.15",
        *,
        record_dir: str | Path | None = None,
        tcp_offset: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        q0: Sequence[float] = HOME_Q,
        permit_timeout_s: float | None = None,
        protective_unlock_delay_s: float = 5.0,
        noise_std_rad: float = 2.5e-5,
        decelerations: StopDecelerations | None = None,
        seed: int | None = None,
        ports: tuple[int, int, int] = (RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORT),
    ) -> None:
        if version not in VERSIONS:
            raise ValueError(f"version {version!r}: one of {sorted(VERSIONS)}")
        self.host = host
        self.version = version
        self.recorder = Recorder(record_dir) if record_dir is not None else None
        self.ctrl = URController(
            VERSIONS[version],
            q0=q0,
            tcp_offset=tcp_offset,
            noise_std_rad=noise_std_rad,
            seed=seed,
            permit_timeout_s=permit_timeout_s,
            protective_unlock_delay_s=protective_unlock_delay_s,
            decelerations=decelerations or StopDecelerations(),
            on_event=self._on_event,
        )
        self.rtde = RTDEServer(self.ctrl, host, ports[0])
        self.dashboard = DashboardServer(self.ctrl, host, ports[1])
        self.script = ScriptServer(self.ctrl, host, ports[2])
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._started = False
        self.overruns = 0
        self.slips = 0  # stalls longer than MAX_CATCH_UP_S (the controller clock slipped)
        self._period_log: list[float] = []

    # --- lifecycle ------------------------------------------------------------------------------------
    def start(self, *, threaded: bool = True) -> UR5Sim:
        started: list[RTDEServer | DashboardServer | ScriptServer] = []
        try:
            for srv in (self.rtde, self.dashboard, self.script):
                srv.start()
                started.append(srv)
        except OSError:
            for srv in started:
                srv.stop()
            raise
        self._started = True
        if threaded:
            self._thread = threading.Thread(target=self._run, name=f"ur5sim-{self.host}", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._started:
            for srv in (self.rtde, self.dashboard, self.script):
                srv.stop()
            self._started = False
        if self.recorder is not None:
            self.recorder.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()

    # --- the clock --------------------------------------------------------------------------------------
    @property
    def rate_hz(self) -> float:
        return 1.0 / self.ctrl.dt

    def step(self, dt: float | None = None) -> None:
        """Advance by ``dt`` seconds (rounded to whole controller cycles; default one cycle)."""
        n = 1 if dt is None else max(1, round(dt / self.ctrl.dt))
        for _ in range(n):
            self._cycle()

    def _cycle(self) -> None:
        self.ctrl.tick()
        if self.recorder is None and not self.rtde.has_subscribers():
            return
        snap = self.ctrl.snapshot()
        self.rtde.publish(snap, self.ctrl.ticks)
        if self.recorder is not None:
            self.recorder.sample(snap, self.ctrl.motion.mode.value)

    #: a stall longer than this is not caught up (the physics would race through it): the clock slips
    MAX_CATCH_UP_S = 1.0

    def _run(
        self,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        cycles: int | None = None,
    ) -> None:
        """The controller thread: one cycle per period, on a clock that keeps real time.

        A real controller's clock is real time, and clients judge freshness by its ``timestamp``
        (ticks x dt). When the thread falls behind (machine busy, GIL), the missed periods are ticked without
        publishing the backlog, and the deadline advances by exactly those periods: the time the catch-up
        itself takes is caught up on the next pass, so the controller clock never drifts behind the wall
        clock (it drifted to 0.9x under a 500 Hz host when the catch-up time was dropped)."""
        period = self.ctrl.dt
        next_t = clock()
        last = next_t
        n = 0
        while not self._stop.is_set() and (cycles is None or n < cycles):
            n += 1
            next_t += period
            delay = next_t - clock()
            if delay > 0:
                sleep(delay)
            elif delay < -5 * period:  # far behind: catch up without publishing the backlog (a real controller
                # publishes every cycle; skipping only past 5 periods keeps the stream gap-free under ordinary jitter)
                self.overruns += 1
                behind = int(-delay / period)
                if behind * period > self.MAX_CATCH_UP_S:
                    self.slips += 1
                    next_t = clock()
                else:
                    for _ in range(behind):
                        self.ctrl.tick()
                        if self.recorder is not None:  # the ground truth has every cycle, published or not
                            self.recorder.sample(self.ctrl.snapshot(), self.ctrl.motion.mode.value)
                    next_t += behind * period
            now = clock()
            if len(self._period_log) < 100000:
                self._period_log.append(now - last)
            last = now
            try:
                self._cycle()
            except Exception:
                log.exception("UR5 sim cycle failed")

    def cycle_periods(self) -> list[float]:
        """Measured wall-clock periods of the controller thread (for jitter reports)."""
        return list(self._period_log)

    # --- world inputs -----------------------------------------------------------------------------------
    def set_safeguard_permit(self, permit: bool) -> None:
        self.ctrl.set_safeguard_permit(permit)

    def trigger_emergency_stop(self) -> None:
        self.ctrl.trigger_emergency_stop()

    def release_emergency_stop(self) -> None:
        self.ctrl.release_emergency_stop()

    def trigger_protective_stop(self, reason: str = "external") -> None:
        self.ctrl.trigger_protective_stop(reason)

    def drop_rtde_clients(self, seconds: float = 0.0) -> int:
        """Fault: every RTDE connection cut (a pulled network cable), new ones refused for ``seconds``."""
        return self.rtde.drop_clients(seconds)

    # --- ground truth -----------------------------------------------------------------------------------
    def tcp_pose(self) -> Vec:
        """Actual TCP pose [x, y, z, rx, ry, rz] in the base frame (m, rotation vector)."""
        return self.ctrl.tcp_pose()

    def joint_positions(self) -> Vec:
        with self.ctrl.lock:
            return np.array(self.ctrl.actual_q)

    @property
    def events(self) -> list[Event]:
        with self.ctrl.lock:
            return list(self.ctrl.events)

    @property
    def dashboard_log(self) -> list[str]:
        """Every dashboard command line received, in order."""
        return list(self.dashboard.log)

    @property
    def safety_status_bits(self) -> int:
        return self.ctrl.safety_status_bits

    def _on_event(self, ev: Event) -> None:
        log.info("ur5 %s t=%.3f %s %s", self.host, ev.t, ev.kind, ev.detail)
        if self.recorder is not None:
            self.recorder.event(ev)
