"""``raess sim all``: the simulated operating room in one world process.

Starts the UR5 simulator (RTDE, dashboard, script ports on a loopback address), the NDI tracker (a pty
for the Vicra, TCP for the Vega), the sim-I/O socket and the firmware (native binary; it connects to the
world and speaks SLCAN on its own pty, or SocketCAN), then runs the world at 1 kHz: hand, tissue force,
IMU and pedals into the firmware, its run permit into the UR5's safeguard input. ``endpoints.json`` in the
run directory says where everything is. Stops everything it started on SIGTERM / SIGINT / ``shutdown``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from raess.config import load_config
from raess.firmware import FirmwareProcess
from raess.sockpath import release, socket_path

from raess_sim.ndi.device import NDISim
from raess_sim.ndi.transport import PtyTransport, TcpTransport
from raess_sim.simio import SimIoServer
from raess_sim.ur5 import HOME_Q, UR5Kinematics, UR5Sim
from raess_sim.world.control import ControlServer
from raess_sim.world.phantom import NasalPhantom
from raess_sim.world.scene import Scene
from raess_sim.world.world import World, WorldOptions


@dataclass
class WorldConfig:
    run_dir: Path
    robot_host: str = "127.0.0.2"
    controller: str = "3.15"
    tracker: str = "vicra"
    firmware_bus: str = "pty"  # "pty" or "can:IFACE"
    lockstep: bool = False
    scenario: str = "idle"
    duration: float | None = None
    config_path: str | None = None
    phantom_ct: str | None = None  # build the phantom from this CT (DICOM folder, NIfTI, .inv3)
    phantom_ct_start: tuple[float, float, float] | None = None  # CT voxel (x, y, z) placed at the nostril
    camera_seed: int = 0  # tracker placement (0: the default)
    firmware_target: str = "native"  # or "avr": the ATmega328P image in the simavr board runner


class WorldProcess:
    def __init__(self, wc: WorldConfig) -> None:
        self.wc = wc
        self.cfg = load_config(wc.config_path)
        self.run_dir = wc.run_dir
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._stop = threading.Event()
        self._started: list[Any] = []
        self.fw: FirmwareProcess | None = None

    def stop(self) -> None:
        self._stop.set()

    def start(self) -> dict[str, Any]:
        cfg, wc = self.cfg, self.wc
        tcp_offset = (0.0, 0.0, cfg["endoscope"]["length_mm"] / 1000.0, 0.0, 0.0, 0.0)  # scope tip = TCP
        kin = UR5Kinematics(tcp_offset)
        home_tip_mm = np.asarray(kin.fk(HOME_Q))[:3] * 1000.0
        scene = Scene.placement(home_tip_mm + np.array([0.0, 0.0, -30.0]), wc.camera_seed)
        (self.run_dir / "scene_truth.json").write_text(json.dumps(scene.truth(), indent=1))
        phantom: Any = NasalPhantom(centre_mm=tuple(scene.nostril_mm), axis=tuple(scene.nasal_axis))
        self.world_from_ct = None
        if wc.phantom_ct:
            from raess.planning.loaders import load_ct

            from raess_sim.world.ct_phantom import CTPhantom

            vol = load_ct(wc.phantom_ct)
            start = vol.voxel_to_mm(np.asarray(wc.phantom_ct_start or (0, 0, 0), float))
            phantom = CTPhantom.placed_at(vol, start, scene.nostril_mm, threshold_hu=cfg["planning"]["threshold_hu"])
            self.world_from_ct = phantom.world_from_ct
        profile = cfg.profile(cfg.default_profile_index)
        self.world = World(
            scene,
            phantom,
            WorldOptions(
                scenario=wc.scenario,
                scope_radius_mm=cfg["endoscope"]["diameter_mm"] / 2,
                eps_high_n=profile["eps_high_n"],
                depth_at_eps_high_mm=cfg["sim"]["world"]["tissue_depth_at_eps_high_mm"],
                adc_full_scale_n=cfg["firmware"]["force"]["adc_full_scale_n"],
                pedal_bounce_ms=cfg["sim"]["world"]["pedal_bounce_ms"],
            ),
            record_dir=self.run_dir,
        )
        self.ur5 = UR5Sim(
            wc.robot_host,
            wc.controller,
            record_dir=self.run_dir / "robot",
            tcp_offset=tcp_offset,
            permit_timeout_s=0.05,
            protective_unlock_delay_s=cfg["sim"]["ur5"]["protective_unlock_delay_s"],
        )
        # the controller's servo cycles are stepped by this process's real-time loop (run), not by a thread
        # of their own: measured, a normal-priority controller thread beside the SCHED_FIFO world loop (one
        # GIL) fell behind by more than 40 ms 10-54 times a run, and then ran its late cycles back to back,
        # each on the newest servo target -- a lurch of the servo (5 % above V_S in a CI run) and holes
        # in the robot's record
        self.ur5.start(threaded=False)
        self._started.append(self.ur5)
        trk = cfg["tracker"]
        ndi = NDISim(
            tools=trk["tools"],
            pose_source=self.world.pose_source,
            model=wc.tracker,
            noise_rms_mm=trk["noise_rms_mm"],
            rot_noise_deg=trk["rot_noise_deg"],
            rate_hz=trk["pose_rate_hz"],
            frame_rate_hz=trk["frame_rate_hz"],
        )
        if wc.tracker == "vega":
            self.tracker = TcpTransport(ndi, wc.robot_host, trk["tcp_port"]).start()
            tracker_ep: dict[str, Any] = {"model": "vega", "tcp": f"{wc.robot_host}:{self.tracker.address[1]}"}
        else:
            self.tracker = PtyTransport(ndi, self.run_dir / "ndi.pty").start()
            tracker_ep = {"model": "vicra", "pty": self.tracker.slave_name, "link": str(self.run_dir / "ndi.pty")}
        tracker_ep["frame0_monotonic"] = ndi.start_time + ndi.time_of_frame(0)  # frame N: + N / frame_rate_hz
        self._started.append(self.tracker)
        # the firmware's outputs are judged stale on the world's own clock, which stands still when this
        # process is stalled: a stall of the whole machine (a VM descheduled, measured here as 25-40 ms with
        # the firmware's clock and the host's loop stalled at the same instant) freezes firmware and world
        # together and is no dead firmware; a firmware stalled alone still goes stale while the world runs
        self._world_t = 0.0
        self.simio = SimIoServer(
            socket_path(self.run_dir / "sim-io.sock"), permit_timeout_s=cfg["sim_io"]["permit_timeout_ms"] / 1000,
            clock=lambda: self._world_t,
        )  # fmt: skip
        can = wc.firmware_bus.removeprefix("can:") if wc.firmware_bus.startswith("can:") else None
        self.fw = FirmwareProcess(
            self.run_dir, pty=can is None, can=can, sim_io=self.simio.path, lockstep=wc.lockstep,
            target=wc.firmware_target,
        )  # fmt: skip
        self.simio.accept(5.0)
        self.control = ControlServer(socket_path(self.run_dir / "control.sock"), self._handlers())
        baud, bitrate = cfg["bus"]["serial_baud"], cfg["bus"]["can_bitrate"]
        endpoints = {
            "world_pid": os.getpid(),
            "run_dir": str(self.run_dir),
            "robot": {"host": wc.robot_host, "controller": wc.controller, "rtde": 30004, "dashboard": 29999,
                      "script": 30003, "record": str(self.run_dir / "robot")},
            "tracker": tracker_ep,
            "firmware": {"pid": self.fw.proc.pid, "target": wc.firmware_target,
                         "bus": self.fw.spec(baud, bitrate) if can is None else f"socketcan:{can}",
                         "lockstep": wc.lockstep},
            "sim_io": self.simio.path,
            "control": self.control.path,
            "ground_truth": str(self.run_dir / "world.csv"),
            "phantom": {"ct": wc.phantom_ct, "world_from_ct": None if self.world_from_ct is None
                        else self.world_from_ct.tolist()},
        }  # fmt: skip
        tmp = self.run_dir / ".endpoints.json.tmp"
        tmp.write_text(json.dumps(endpoints, indent=1))
        os.replace(tmp, self.run_dir / "endpoints.json")
        self.world.event("world_started", endpoints=endpoints)
        return endpoints

    def _handlers(self) -> dict[str, Any]:
        w = self.world
        return {
            "status": lambda r: {**w.status(), "safety_status_bits": self.ur5.safety_status_bits,
                                 "firmware_alive": bool(self.fw and self.fw.alive)},
            "pedal": lambda r: w.set_pedal(r["which"], bool(r["pressed"])),
            "pedal_chatter": lambda r: w.chatter_pedal(r["which"], float(r["seconds"]), float(r["max_gap_ms"])),
            "force": lambda r: w.set_extra_force(r.get("newtons")),
            "occlude": lambda r: w.occlude(r["tool"], float(r["seconds"])),
            "jump": lambda r: w.jump(r["tool"], r["mm"], float(r["seconds"])),
            "scenario": lambda r: w.set_scenario(r["name"]),
            "point": lambda r: w.point_at(r.get("mm"), float(r.get("seconds", 0.6))),
            "estop": lambda r: self.ur5.trigger_emergency_stop(),
            "protective_stop": lambda r: self.ur5.trigger_protective_stop("world control"),
            "tracker_disconnect": self._tracker_disconnect,
            "rtde_drop": self._rtde_drop,
            "shutdown": lambda r: self.stop(),
        }  # fmt: skip

    def _tracker_disconnect(self, r: dict[str, Any]) -> None:
        seconds = float(r["seconds"])
        self.tracker.disconnect(seconds)
        self.world.event("tracker_disconnect", seconds=seconds)

    def _rtde_drop(self, r: dict[str, Any]) -> None:
        seconds = float(r.get("seconds", 0.0))
        n = self.ur5.drop_rtde_clients(seconds)
        self.world.event("rtde_drop", clients=n, seconds=seconds)

    def run(self) -> int:
        from raess.realtime import try_realtime

        # the world loop (the permit path, and the controller's cycles) only: all-FIFO threads of one Python
        # process convoy on the GIL
        self.world.event("scheduling", text=try_realtime(25))
        t0 = time.monotonic()
        tick = 0
        try:
            while not self._stop.is_set():
                tick += 1
                deadline = t0 + tick * 0.001
                t = tick * 0.001
                self._world_t = t
                inputs = self.world.step(t, np.asarray(self.ur5.tcp_pose()), robot_t=self.ur5.ctrl.t)
                try:
                    self.simio.send_inputs(inputs)
                    if self.wc.lockstep:
                        self.simio.step(inputs.tick_ms, timeout=1.0)
                    self.simio.poll()
                except Exception as exc:
                    self.world.event("sim_io_error", error=str(exc))
                why = self.simio.permit_reason(lockstep=self.wc.lockstep)
                permit = why == "ok"
                self.world.set_permit(permit, why)
                self.ur5.set_safeguard_permit(permit)
                # then the controller's cycles due by t, with the permit just refreshed (a stall of this loop
                # stalls them too: they must not find it stale)
                while self.ur5.ctrl.t + self.ur5.ctrl.dt <= t + 1e-9:
                    self.ur5.step()
                if self.fw and not self.fw.alive and not getattr(self, "_fw_dead", False):
                    self._fw_dead = True
                    self.world.event("firmware_exited", code=self.fw.proc.returncode)
                if self.wc.duration is not None and t >= self.wc.duration:
                    break
                delay = deadline - time.monotonic()
                # always sleep a little: under SCHED_FIFO a loop that never sleeps would starve the machine
                time.sleep(max(delay, 0.0002))
                if delay < -0.1:
                    t0 += -delay  # fell far behind (machine busy): slip rather than race
                    # recorded: the robot's clock slips with the world's, and a host judging freshness on the
                    # controller's clock then reads its states as old until it has learnt the new offset
                    self.world.event("world_slip", behind_ms=round(-delay * 1000.0, 1))
        finally:
            self.shutdown()
        return 0

    def shutdown(self) -> None:
        for closer in (
            lambda: self.control.close(),
            lambda: self.fw.stop() if self.fw else None,
            lambda: self.simio.close(),
            lambda: self.tracker.stop(),
            lambda: self.ur5.stop(),
            lambda: release(self.simio.path),
            lambda: self.world.event("world_stopped"),
            lambda: self.world.close(),
        ):
            with contextlib.suppress(Exception):
                closer()


def main(wc: WorldConfig) -> int:
    wp = WorldProcess(wc)
    signal.signal(signal.SIGTERM, lambda *_: wp.stop())
    signal.signal(signal.SIGINT, lambda *_: wp.stop())
    try:
        endpoints = wp.start()
    except Exception:
        wp.shutdown()
        raise
    print(f"world ready: {wc.run_dir / 'endpoints.json'}", flush=True)
    del endpoints
    return wp.run()
