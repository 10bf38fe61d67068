"""The host process: bus link, robot and tracker clients, fixtures and the control loop, with the operator
socket for the console. Built from the world's ``endpoints.json`` in simulation, or from the same keys
describing real devices.

One loop owns the robot for the life of the host (``docs/control-loop.md``): :meth:`HostRuntime.start`
starts the control loop's thread at bring-up, real-time and on its own CPU, and it runs until
:meth:`HostRuntime.close`. It alone services the link (heartbeat, bus), reads the robot and commands it.
Every other thread -- the procedures of bring-up, a scenario, the operator socket's -- hands work to it:
:meth:`HostRuntime.call` runs a function between two cycles, :meth:`HostRuntime.move` installs a motion
source; nobody else sends on the bus or moves the robot, so there is nothing to hand over and no gap in
the heartbeat between one procedure and the next.
"""

from __future__ import annotations

import contextlib
import json
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from raess.bus import Link, Received, open_bus
from raess.config import Config, firmware_parameters
from raess.control.loop import ControlLoop, TargetPolicy
from raess.control.modes import Mode
from raess.control.operator_socket import OperatorSocket, Request
from raess.control.path_loading import PathExecution
from raess.control.sources import BringUpLimits, MoveSource, Workspace
from raess.devices.robot import RobotClient, describe_safety
from raess.devices.tracker import TrackerClient
from raess.fixtures import FixtureSet
from raess.fixtures.force import ForceFixture
from raess.gc_pauses import PauseMeter
from raess.host_clock import host_uptime_ms
from raess.protocol import ProtocolError
from raess.session import Session
from raess.sockpath import socket_path

ACK_TIMEOUT_S = 0.5
CALL_TIMEOUT_S = 5.0  # a call into the loop thread that has not run by then: the loop is gone or stuck
# the GIL is handed to the waiting loop thread after this long at the latest (CPython's default is 5 ms, more
# than half a 500 Hz cycle): the procedures' and the operator socket's threads share the interpreter with it
SWITCH_INTERVAL_S = 0.0005
T = TypeVar("T")


class LoopGone(RuntimeError):
    """The control loop's thread ended (an exception in a cycle, or the host closing): nothing moves the
    robot any more, and the firmware's host watchdog drops the run permit."""


@dataclass
class PendingAck:
    frame_id: int
    counter: int
    reply: Callable[[dict[str, Any]], None]
    deadline: float
    on_ok: Callable[[], None] | None = None


@dataclass
class Devices:
    """The host's connections: firmware bus, robot, tracker."""

    link: Link
    robot: RobotClient
    tracker: TrackerClient

    @classmethod
    def open(cls, cfg: Config, endpoints: dict[str, Any], session: Session, romfiles: list[str]) -> Devices:
        """The clients' threads (ur-rtde's receiver) start where the calling thread runs -- a host's, on the
        loop's CPU (raess.realtime.host_placement); their processes off it (raess.realtime.unprivileged_children)."""
        link = Link(open_bus(endpoints["firmware"]["bus"]), cfg, session=session)
        robot = RobotClient(endpoints["robot"]["host"], reconnect_interval_s=cfg["robot"]["reconnect_interval_s"])
        session.event("robot_commands", text="ur-rtde's control interface in its own process", pid=robot.commands.pid)
        trk = endpoints["tracker"]
        tracker_cfg: dict[str, Any] = {"romfiles": romfiles}
        if "pty" in trk:
            tracker_cfg |= {"tracker type": "polaris", "serial port": trk["pty"]}
        else:
            host, port = trk["tcp"].rsplit(":", 1)
            tracker_cfg |= {"tracker type": "vega", "ip address": host, "port": int(port)}
        tracker = TrackerClient(tracker_cfg, list(cfg["tracker"]["tools"])).start()
        return cls(link, robot, tracker)


class HostRuntime:
    def __init__(
        self,
        cfg: Config,
        devices: Devices,
        session: Session,
        *,
        registration: np.ndarray | None = None,
        fixtures: FixtureSet | None = None,
        policy: TargetPolicy | None = None,
        nasal_axis: np.ndarray | None = None,
    ) -> None:
        self.cfg = cfg
        self.session = session
        self.link, self.robot, self.tracker = devices.link, devices.robot, devices.tracker
        self.profile_name = cfg["firmware"]["default_profile"]
        if fixtures is None:  # bring-up: the force layer alone until the nostril is fitted
            fixtures = FixtureSet([ForceFixture(cfg.profile(self.profile_name), v_free_mm_s=cfg["fixture"]["v0_mm_s"])])
        self.fixtures = fixtures
        self.force_fixture = next((f for f in fixtures.fixtures if isinstance(f, ForceFixture)), None)
        self.bringup = BringUpLimits.from_config(cfg)
        self.workspace: Workspace | None = None  # set from the robot's first state (start)
        self._calls: deque[tuple[Callable[[], Any], Future[Any]]] = deque()
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        self._failure: BaseException | None = None
        self.loop = ControlLoop(
            cfg, self.robot, self.link, self.tracker, fixtures, policy, registration, session=session,
            **({"nasal_axis": nasal_axis} if nasal_axis is not None else {}),
        )  # fmt: skip
        self.loop.frame_hooks.append(self._on_frame)
        self.operator = OperatorSocket(socket_path(session.dir / "host.sock"))
        (session.dir / "host_endpoints.json").write_text(json.dumps({"operator_socket": self.operator.path}))
        self._acks: list[PendingAck] = []
        # the collector's pauses while the host prepared (raess.scenarios.runner.prepare_host), for the record
        self.preparation_pauses: PauseMeter | None = None
        self._events: list[dict[str, Any]] = []
        self._next_status = 0.0
        self.paths = PathExecution(self)  # planned-path execution (load_path / unload_path)
        self.event("host", "host started")

    # ---- events and frames -----------------------------------------------------------------------
    def event(self, kind: str, text: str) -> None:
        self._events = [*self._events[-49:], {"t": time.time(), "kind": kind, "text": text}]
        self.session.event(kind, text=text)

    def _on_frame(self, r: Received) -> None:
        if r.name == "Force" and self.force_fixture is not None and r.usable:
            self.force_fixture.update(str(r.signals["Zone"]))
        if r.name == "CmdAck":
            for p in list(self._acks):
                if r.signals["AckedId"] == p.frame_id and r.signals["AckedCounter"] == p.counter:
                    self._acks.remove(p)
                    ok = r.signals["Result"] == "OK"
                    p.reply({"ok": ok, "reply": str(r.signals["Result"])})
                    self.event("ack", f"{r.signals['Result']} for frame {p.frame_id:#x}")
                    if ok and p.on_ok:
                        p.on_ok()

    # ---- operator commands -----------------------------------------------------------------------
    def _command(self, name: str, reply: Callable[[dict[str, Any]], None], on_ok=None, **signals: Any) -> None:
        try:
            data, _ = self.link.send_command(name, signals)
        except ProtocolError as exc:
            reply({"ok": False, "reply": str(exc)})
            return
        self._acks.append(
            PendingAck(data.arbitration_id, data.data[1] & 0x0F, reply, time.monotonic() + ACK_TIMEOUT_S, on_ok)
        )

    def handle(self, req: Request) -> None:
        c, reply = req.cmd, req.reply
        name = c.get("cmd")
        self.event("operator", f"{name} { ({k: v for k, v in c.items() if k != 'cmd'}) }")
        try:
            if name == "inhibit":
                self.loop.operator.inhibit = bool(c["value"])
                reply({"ok": True, "reply": "following inhibited" if c["value"] else "following allowed"})
            elif name == "clean":
                self.loop.operator.clean_requested = True
                reply({"ok": True, "reply": "lens cleaning requested"})
            elif name == "stop":
                self.link.send("StopRequest", Source="CONSOLE", HostUptimeMs=host_uptime_ms())
                reply({"ok": True, "reply": "stop sent"})
            elif name == "clear_stop":
                self._command("StopClearReq", reply, ClearReason=str(c["reason"]))
            elif name == "profile":
                idx = self.cfg.tissue_names.index(c["name"])

                def switched(n: str = c["name"]) -> None:
                    self.profile_name = n
                    if self.force_fixture is not None:
                        self.force_fixture.update(self.force_fixture.zone, self.cfg.profile(n))

                self._command("ProfileCmd", reply, on_ok=switched, ProfileId=idx)
            elif name == "set_param":
                params = {p.name: p for p in firmware_parameters(self.cfg)}
                p = params[c["name"]]
                raw = p.to_raw(float(c["value"]))
                if not p.raw_min <= raw <= p.raw_max:
                    reply({"ok": False, "reply": f"{p.name}: {c['value']} {p.unit} outside "
                                                 f"{p.raw_min * p.scale:g}..{p.raw_max * p.scale:g}"})  # fmt: skip
                    return
                self._command("ConfigCmd", reply, ParamId=p.name, **{p.signal: float(c["value"])})
            elif name == "strategy":
                pol = self.loop.policy
                if hasattr(pol, "set_strategy"):
                    pol.set_strategy(float(c["d_ie_mm"]), float(c["theta_ie_deg"]))
                    reply({"ok": True, "reply": f"strategy {c['d_ie_mm']} mm / {c['theta_ie_deg']} deg"})
                else:
                    reply({"ok": False, "reply": "this tracking policy has no strategies"})
            elif name == "load_path":
                self.paths.request(c, reply)  # answered when checked and installed (raess.control.path_loading)
            elif name == "unload_path":
                self.paths.unload(reply)
            else:
                reply({"ok": False, "reply": f"unknown command {name!r}"})
        except (KeyError, ValueError, TypeError) as exc:
            reply({"ok": False, "reply": f"{name}: bad arguments ({exc})"})

    # ---- status ----------------------------------------------------------------------------------
    def status(self) -> dict[str, Any]:
        link, loop = self.link, self.loop
        st, fs, force, ped = (link.latest(n) for n in ("SafetyState", "FwStatus", "Force", "Pedals"))
        acc, gyr = link.latest("ImuAccel"), link.latest("ImuGyro")
        robot = self.robot._last
        prof = self.cfg.profile(self.profile_name)
        lim = loop.limit
        comp = sorted(loop.stats.compute_s[-2000:])
        return {
            "t": time.time(),
            "mode": loop.mode.value,
            "status": int(loop.status),
            "status_name": loop.status.name,
            "reason": loop.reason,
            "inhibit": loop.operator.inhibit,
            "robot": {
                "tcp_mm": robot.tcp_mm.round(2).tolist() if robot else None,
                "speed_mm_s": robot.speed_mm_s if robot else 0.0,
                "safety_bits": robot.safety_bits if robot else 0,
                "safety": describe_safety(robot.safety_bits) if robot else "no data",
                "fresh": self.robot.age() <= self.cfg["robot"]["state_timeout_ms"] / 1000.0,
            },
            "allowed": {
                "speed_mm_s": lim.speed_mm_s if lim else 0.0,
                "source": lim.source if lim else "",
                "layer": lim.layer if lim else "",
                "limits": self._limits(),
            },
            "tracker": {
                "tools": {n: self.tracker.is_fresh(n, 0.15) for n in self.cfg["tracker"]["tools"]},
                "rate_hz": self.cfg["tracker"]["pose_rate_hz"],
                "fresh": self.tracker.is_fresh("instrument", 0.15),
                "error": self.tracker.error,
            },
            "firmware": {
                "fresh": link.is_fresh("SafetyState"),
                "state": str(st.signals["State"]) if st else "no data",
                "reason": str(st.signals["Reason"]) if st else "",
                "latched": bool(st.signals["Latched"]) if st else False,
                "permit": bool(st.signals["RunPermit"]) if st else False,
                "uptime_ms": int(st.signals["UptimeMs"]) if st else 0,
                "rejected": int(fs.signals["RejectedFrames"]) if fs else 0,
                "fault_flags": int(fs.signals["FaultFlags"]) if fs else 0,
                "mode": str(st.signals["Mode"]) if st else "",
            },
            "force": {
                **({k.lower(): float(force.signals[k]) for k in ("Fx", "Fy", "Fz")} if force else {}),
                "magnitude": float(force.signals["Magnitude"]) if force else 0.0,
                "zone": str(force.signals["Zone"]) if force else "no data",
                "profile": self.profile_name,
                "eps_low_n": prof["eps_low_n"],
                "eps_high_n": prof["eps_high_n"],
            },
            "pedals": {
                "left": bool(ped.signals["LeftPressed"]) if ped else False,
                "right": bool(ped.signals["RightPressed"]) if ped else False,
                "left_presses": int(ped.signals["LeftPressCount"]) if ped else 0,
                "right_presses": int(ped.signals["RightPressCount"]) if ped else 0,
            },
            "imu": {
                "accel": [float(acc.signals[k]) for k in ("Ax", "Ay", "Az")] if acc else [0.0] * 3,
                "gyro": [float(gyr.signals[k]) for k in ("Gx", "Gy", "Gz")] if gyr else [0.0] * 3,
            },
            "strategy": getattr(loop.policy, "strategy_dict", lambda: {})(),
            "path": self.paths.status(),
            "stats": {
                "cycles": loop.stats.cycles,
                "deadline_misses": loop.stats.deadline_misses,
                "p99_compute_ms": 1000 * comp[int(0.99 * (len(comp) - 1))] if comp else 0.0,
            },
            "events": self._events[-50:],
        }

    def _limits(self) -> list[dict[str, Any]]:
        """Every fixture's limit, with the hyperboloid split into its three constraints (their ratios k)."""
        loop, out = self.loop, []
        for f, lim in zip(self.fixtures.fixtures, loop.limits, strict=False):
            parts = f.constraint_limits(loop.endoscope) if hasattr(f, "constraint_limits") and loop.endoscope else [lim]
            out += [{"source": x.source, "layer": x.layer, "speed_mm_s": x.speed_mm_s, "ratio": x.ratio} for x in parts]
        return out

    def after_cycle(self) -> None:
        for req in self.operator.pending():
            self.handle(req)
        self.paths.poll()
        now = time.monotonic()
        for p in [p for p in self._acks if now > p.deadline]:
            self._acks.remove(p)
            p.reply({"ok": False, "reply": "no acknowledgement from the firmware"})
            self.event("ack", f"timeout for frame {p.frame_id:#x}")
        if now >= self._next_status:
            self._next_status = now + 0.1
            self.operator.publish(self.status())

    # ---- the loop's thread: started at bring-up, ended by close() --------------------------------------
    def start(self) -> HostRuntime:
        """Start the control loop's thread (idempotent). From here on it alone services the link and commands
        the robot; the bring-up workspace is centred on the robot's pose now."""
        if self._thread is not None:
            return self
        self.workspace = Workspace(self.robot.read().tcp_mm.copy(), self.bringup.workspace_half_mm)
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._serve, name="raess-control-loop", daemon=True)
        self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _serve(self) -> None:
        from raess.gc_pauses import freeze_for_realtime
        from raess.realtime import onto_loop_cpu, try_realtime

        self.event("scheduling", try_realtime())
        self.event("cpu", onto_loop_cpu())
        freeze_for_realtime()  # no walk over the set-up's objects inside the loop (raess.gc_pauses)
        self._record_preparation_pauses()
        meter = PauseMeter()
        loop = self.loop
        t0, k = time.monotonic(), 0
        try:
            while not self._closing.is_set():
                self._run_calls()
                loop.cycle()
                t_house = time.monotonic()
                self.after_cycle()
                house = time.monotonic() - t_house
                if house > loop.period:  # the operator socket, acks, status: outside the cycle's own clock
                    self.event("slow_housekeeping", f"{house * 1000:.1f} ms after the cycle")
                for gen, d in meter.take():
                    self.event("gc_pause", f"generation {gen}: {d * 1000:.1f} ms")
                k += 1
                t0 = self._pace(loop.period, t0, k)
        except BaseException as exc:  # recorded; the heartbeat has stopped, so the firmware drops the permit
            self._failure = exc
            self.session.event("loop_failed", text=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
            try:
                self.loop.hold_for_shutdown()
            except Exception as hold_exc:
                self.session.event("close_error", text=f"hold after the loop failed: {hold_exc}")
        finally:
            meter.close()
            for _fn, fut in self._drain_calls():
                fut.set_exception(LoopGone("the control loop ended"))

    def _drain_calls(self) -> list[tuple[Callable[[], Any], Future[Any]]]:
        out = []
        while self._calls:
            out.append(self._calls.popleft())
        return out

    def _run_calls(self) -> None:
        for fn, fut in self._drain_calls():
            if fut.set_running_or_notify_cancel():
                try:
                    fut.set_result(fn())
                except Exception as exc:
                    fut.set_exception(exc)

    def _check_alive(self) -> None:
        if self._failure is not None:
            raise LoopGone(f"the control loop failed: {type(self._failure).__name__}: {self._failure}")
        if self._thread is not None and not self._thread.is_alive():
            raise LoopGone("the control loop has ended")

    def call_soon(self, fn: Callable[[], T]) -> Future[T]:
        """Run ``fn`` in the loop's thread before its next cycle; the future has its result. Before the thread
        has started (or from inside it), ``fn`` runs at once."""
        fut: Future[T] = Future()
        if self._thread is None or threading.current_thread() is self._thread:
            fut.set_running_or_notify_cancel()
            try:
                fut.set_result(fn())
            except Exception as exc:
                fut.set_exception(exc)
            return fut
        self._check_alive()
        self._calls.append((fn, fut))
        return fut

    def call(self, fn: Callable[[], T], timeout: float = CALL_TIMEOUT_S) -> T:
        """Run ``fn`` in the loop's thread between two cycles and return its result (or raise its error)."""
        fut = self.call_soon(fn)
        try:
            return fut.result(timeout)
        except TimeoutError:
            self._check_alive()
            raise LoopGone(f"the control loop did not run a call in {timeout} s") from None

    def set_following(
        self, registration: np.ndarray, fixtures: FixtureSet, policy: TargetPolicy, nasal_axis: np.ndarray
    ) -> None:
        """Bring-up is done: the tracker registration, the fixtures and the following policy, installed
        together between two cycles."""

        def install() -> None:
            loop = self.loop
            loop.registration, loop.fixtures, loop.policy = registration, fixtures, policy
            loop.nasal_axis = np.asarray(nasal_axis, float)
            self.fixtures = fixtures
            self.force_fixture = next((f for f in fixtures.fixtures if isinstance(f, ForceFixture)), None)
            if self.force_fixture is not None:  # the zone the firmware reports now, not the new fixture's None
                force = self.link.latest("Force")
                zone = str(force.signals["Zone"]) if force else None
                self.force_fixture.update(zone, self.cfg.profile(self.profile_name))

        self.call(install)

    def set_policy(self, policy: TargetPolicy) -> None:
        """Replace the following policy between two cycles (a scenario's probe, the planned path)."""
        self.call(lambda: setattr(self.loop, "policy", policy))

    def move(self, goal_4x4_mm: np.ndarray, name: str = "procedure move") -> MoveSource:
        """Install a procedure move (raess.control.sources.MoveSource) in the loop; returns it (its ``done``).

        The goal must lie inside the bring-up workspace box; the loop moves only while the left pedal is held
        and every input is fresh, at no more than the bring-up limits and the force layer allow."""
        if self.workspace is not None:
            self.workspace.check(np.asarray(goal_4x4_mm, float)[:3, 3], name)
        src = MoveSource(np.asarray(goal_4x4_mm, float), self.bringup, name=name)
        self.call(lambda: setattr(self.loop, "source", src))
        return src

    def end_move(self, src: MoveSource) -> None:
        """Take a procedure's source out of the loop (done, or abandoned)."""
        self.call(lambda: setattr(self.loop, "source", None) if self.loop.source is src else None)

    @property
    def stopped(self) -> bool:
        return self.loop.mode is Mode.STOPPED

    def run(self, duration: float | None = None, should_stop: Callable[[], bool] = lambda: False) -> None:
        """Let the loop run for ``duration`` s (None: until ``should_stop``), starting it if needed; the caller
        waits. Raises LoopGone if the loop's thread ends meanwhile."""
        self.start()
        t0 = time.monotonic()
        while not should_stop() and (duration is None or time.monotonic() - t0 < duration):
            self._check_alive()
            time.sleep(0.005)
        self._check_alive()

    def _record_preparation_pauses(self) -> None:
        meter, self.preparation_pauses = self.preparation_pauses, None
        if meter is not None:
            for gen, d in meter.take():
                self.event("gc_pause", f"generation {gen}: {d * 1000:.1f} ms, before the loop")
            meter.close()

    @staticmethod
    def _pace(period: float, t0: float, k: int) -> float:
        """Sleep to the next cycle's start; far behind, resynchronise rather than burst."""
        delay = t0 + k * period - time.monotonic()
        # always sleep a little: under SCHED_FIFO a loop that never sleeps would starve the machine
        time.sleep(max(delay, 0.0002))
        if delay < -10 * period:
            t0 = time.monotonic() - k * period
        return t0

    def close(self) -> None:
        """End the loop's thread (the robot held first), then every device."""
        if self._thread is not None and self._thread.is_alive():
            with contextlib.suppress(Exception):
                self.call(self._hold_now, timeout=1.0)
        self._closing.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        closers = (self._record_preparation_pauses, self.operator.close, self.loop.close, self.tracker.stop,
                   self.robot.close, self.link.close)  # fmt: skip
        for f in closers:
            try:
                f()
            except Exception as exc:
                self.session.event("close_error", text=str(exc))

    def _hold_now(self) -> None:
        self.loop.source = None
        self.loop.hold_for_shutdown()


def load_endpoints(path: str | Path) -> dict[str, Any]:
    import json

    return json.loads(Path(path).read_text())
