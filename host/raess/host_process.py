"""``raess host``: the host process on a running (simulated) OR — prepare, then follow until signalled.

Reads the world's ``endpoints.json``, clears the firmware's power-on stop, registers the tracker, fits the
nostril (the simulated surgeon traces it through the world's control socket), then runs the control loop
with the operator socket ``host.sock`` in the session directory, which the console connects to.
"""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

from raess.config import load_config
from raess.session import Session


def main(endpoints_path: Path, session_dir: Path, quick: bool = True) -> int:
    from raess_sim.world.control import ControlClient

    from raess.scenarios.runner import close_runtime, prepare_host

    endpoints = json.loads(endpoints_path.read_text())
    cfg = load_config()
    session = Session(session_dir)
    ctl = ControlClient(endpoints["control"])
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    runtime = prepare_host(cfg, endpoints, session, ctl, quick, log=lambda m: print(f"[host] {m}", flush=True))
    ctl.call("scenario", name="wander")
    print(f"[host] ready: {runtime.operator.path}", flush=True)
    try:
        runtime.run(None, should_stop=lambda: stop["now"])
    finally:
        close_runtime(runtime)
        ctl.close()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
