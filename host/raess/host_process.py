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


def main(
    endpoints_path: Path,
    session_dir: Path,
    quick: bool = True,
    hyperboloid: bool = True,
    hand: str | None = "wander",
    halt_on_stop: bool = False,
) -> int:
    """``hyperboloid=False``: paper 1's Fig. 10 set-up ("without the virtual fixtures constraints"; the force
    layer stays). ``hand``: the world's hand trajectory once ready (None: leave it to the caller).
    ``halt_on_stop``: a stop during bring-up ends the host with its reason (tests) instead of waiting for the
    operator's clear at the console."""
    from raess_sim.world.control import ControlClient

    from raess.scenarios.runner import close_runtime, prepare_host

    endpoints = json.loads(endpoints_path.read_text())
    cfg = load_config()
    session = Session(session_dir)
    ctl = ControlClient(endpoints["control"])
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    runtime = prepare_host(
        cfg, endpoints, session, ctl, quick, log=lambda m: print(f"[host] {m}", flush=True), hyperboloid=hyperboloid,
        halt_on_stop=halt_on_stop,
    )  # fmt: skip
    if hand:
        ctl.call("scenario", name=hand)
    print(f"[host] ready: {runtime.operator.path}", flush=True)
    try:
        runtime.run(None, should_stop=lambda: stop["now"])
    finally:
        close_runtime(runtime)
        ctl.close()
        session.close()
    return 0


def cli(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m raess.host_process", description=__doc__.splitlines()[0])
    ap.add_argument("endpoints", type=Path)
    ap.add_argument("session_dir", type=Path)
    ap.add_argument("--no-hyperboloid", action="store_true", help="without the virtual fixtures (paper 1 Fig. 10)")
    ap.add_argument("--hand", default="wander", help="the world's hand trajectory once ready; 'none' leaves it")
    ap.add_argument("--halt-on-stop", action="store_true", help="a stop during bring-up ends the host (tests)")
    a = ap.parse_args(argv)
    return main(a.endpoints, a.session_dir, hyperboloid=not a.no_hyperboloid,
                hand=None if a.hand == "none" else a.hand, halt_on_stop=a.halt_on_stop)  # fmt: skip


if __name__ == "__main__":
    sys.exit(cli())
