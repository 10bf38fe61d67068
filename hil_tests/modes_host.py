"""The host for the mode tests, as its own process: ``python modes_host.py ENDPOINTS_JSON SESSION_DIR``.

The real host (:func:`raess.scenarios.runner.prepare_host`: clear the power-on stop, hand-eye registration,
nostril fit, then the control loop with its operator socket), set up as for paper 1's Fig. 10 tracking
experiment, "without the virtual fixtures constraints": the hyperboloid is left out so that the hand's
free-space motion is followed at up to V_0, and the mode logic is what limits the robot. The force layer
stays (a safety layer, not a virtual fixture). Prints ``ready: OPERATOR_SOCKET`` once the loop runs.
"""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path


def main(endpoints_path: Path, session_dir: Path) -> int:
    from raess.config import load_config
    from raess.fixtures import FixtureSet
    from raess.scenarios.runner import close_runtime, prepare_host
    from raess.session import Session
    from raess_sim.world.control import ControlClient

    endpoints = json.loads(endpoints_path.read_text())
    session = Session(session_dir)
    ctl = ControlClient(endpoints["control"])
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    runtime = prepare_host(load_config(), endpoints, session, ctl, True, log=lambda m: print(f"[host] {m}", flush=True))
    free = FixtureSet([f for f in runtime.fixtures.fixtures if getattr(f, "name", "") != "hyperboloid"])
    runtime.fixtures = runtime.loop.fixtures = free
    session.event("fixtures", names=[getattr(f, "name", "?") for f in free.fixtures])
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
