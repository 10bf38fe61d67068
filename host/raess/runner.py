"""``raess run-or``: bring up the simulated operating room and watch it.

Today this is the walking skeleton: the world's sim-I/O end (idle sensors), the native firmware on a pty
speaking SLCAN, and the host link sending its 50 Hz heartbeat and showing what the firmware reports. The
UR5 and NDI simulators and the operator console join here as their issues land. Every frame and event is
recorded to a session directory.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from raess.bus import Link, open_bus
from raess.config import load_config
from raess.firmware import FirmwareProcess
from raess.session import Session


def run_or(duration: float | None, session_root: str) -> int:
    from raess_sim.simio import Inputs, SimIoServer

    cfg = load_config()
    session = Session.create(session_root)
    interactive = sys.stdout.isatty() and duration is None
    if duration is None and not interactive:
        duration = 5.0
    with tempfile.TemporaryDirectory(prefix="raess-or-") as tmp:
        world = SimIoServer(os.path.join(tmp, "io.sock"), permit_timeout_s=cfg["sim_io"]["permit_timeout_ms"] / 1000)
        fw = FirmwareProcess(Path(tmp), sim_io=world.path)
        world.accept(5.0)
        link = Link(open_bus(fw.spec(cfg["bus"]["serial_baud"], cfg["bus"]["can_bitrate"])), cfg, session=session)
        session.event("run_started", firmware_pty=fw.pty, sim_io=world.path)
        t0 = time.monotonic()
        next_hb = next_print = t0
        try:
            while duration is None or time.monotonic() - t0 < duration:
                now = time.monotonic()
                if now >= next_hb:
                    link.send("HostHeartbeat", HostState="READY", HostUptimeMs=int((now - t0) * 1000))
                    world.send_inputs(Inputs(tick_ms=int((now - t0) * 1000)))
                    next_hb += 0.020
                while link.poll(0.0) is not None:
                    pass
                world.poll()
                if now >= next_print:
                    st = link.latest("SafetyState")
                    fs = link.latest("FwStatus")
                    safety = f"{st.signals['State']}/{st.signals['Reason']}" if st else "no data"
                    print(
                        f"t={now - t0:6.1f}s safety={safety} fresh={link.is_fresh('SafetyState')} "
                        f"fw_uptime={fs.signals['UptimeMs'] if fs else '-'}ms permit={world.permit()} "
                        f"rejected(host)={link.rejected}",
                        flush=True,
                    )
                    next_print += 1.0
                time.sleep(0.002)
        except KeyboardInterrupt:
            pass
        finally:
            link.close()
            code = fw.stop()
            world.close()
            session.event("run_stopped", firmware_exit=code)
            session.close()
    print(f"session recorded to {session.dir}")
    return 0
