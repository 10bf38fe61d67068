"""Command line: ``python -m raess_sim.ur5 --host 127.0.0.x [--version 3.15|5.11] [--record DIR]``.

``add_arguments`` / ``run`` let the host CLI mount the same command (``raess sim ur5``).
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading

from raess_sim.ur5.sim import VERSIONS, UR5Sim


def _floats(text: str) -> list[float]:
    vals = [float(x) for x in text.split(",")]
    if len(vals) != 6:
        raise argparse.ArgumentTypeError("six comma-separated numbers")
    return vals


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.2", help="loopback address to serve on (default 127.0.0.2)")
    parser.add_argument("--version", choices=sorted(VERSIONS), default="3.15", help="controller software to mimic")
    parser.add_argument("--record", metavar="DIR", help="write ground truth (ur5_truth.csv, ur5_events.jsonl) here")
    parser.add_argument("--tcp", type=_floats, default=[0.0] * 6, metavar="X,Y,Z,RX,RY,RZ", help="TCP offset")
    parser.add_argument("--q0", type=_floats, default=None, metavar="Q0,...,Q5", help="start joints (rad)")
    parser.add_argument("--permit-timeout-ms", type=float, default=None, help="stale run permit -> safeguard stop")
    parser.add_argument("--seed", type=int, default=None, help="noise seed")
    parser.add_argument("-v", "--verbose", action="store_true")


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(asctime)s %(message)s")
    kwargs = {} if args.q0 is None else {"q0": args.q0}
    sim = UR5Sim(
        args.host,
        args.version,
        record_dir=args.record,
        tcp_offset=args.tcp,
        permit_timeout_s=None if args.permit_timeout_ms is None else args.permit_timeout_ms / 1000.0,
        seed=args.seed,
        **kwargs,
    )
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    try:
        sim.start()
    except OSError as exc:
        print(f"ur5 sim: cannot listen on {args.host}: {exc}")
        return 1
    print(
        f"ur5 sim ({args.version}, {sim.rate_hz:.0f} Hz) on {args.host}: RTDE 30004, dashboard 29999, script 30003",
        flush=True,
    )
    try:
        done.wait()
    finally:
        sim.stop()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m raess_sim.ur5", description="Simulated UR5 controller")
    add_arguments(parser)
    return run(parser.parse_args(argv))
