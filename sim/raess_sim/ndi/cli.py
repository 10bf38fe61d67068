"""``python -m raess_sim.ndi`` / ``raess sim ndi``: serve the simulated NDI tracker.

Prints one line when ready, ``ndi pty: /dev/pts/N`` or ``ndi tcp: HOST:PORT``, then serves until
SIGINT/SIGTERM (or, with ``--exit-on-stdin-eof``, until its stdin closes: tests use this so a dead
test process never leaves a simulator behind).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from types import FrameType

from raess_sim.ndi.device import MODELS, NDISim, Occlusion
from raess_sim.ndi.poses import DEFAULT_TOOLS
from raess_sim.ndi.transport import PtyTransport, TcpTransport


def _tcp(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host:
        host, port = text, "8765"
    try:
        return host, int(port)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}") from exc


def _occlusion(text: str) -> Occlusion:
    try:
        tool, start, end = text.rsplit(":", 2)
        return Occlusion(tool, float(start), float(end))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected TOOL:START_S:END_S, got {text!r}") from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    link = parser.add_mutually_exclusive_group(required=True)
    link.add_argument("--pty-link", metavar="PATH", help="serve on a pty (Vicra, serial); symlink PATH to it")
    link.add_argument("--tcp", metavar="HOST:PORT", type=_tcp, help="serve on TCP (Vega), loopback only")
    parser.add_argument("--model", choices=sorted(MODELS), help="default: vicra on a pty, vega on TCP")
    parser.add_argument("--firmware-string", help="VER 'Freeze Tag:' value (selects BX or TX in the client)")
    parser.add_argument("--tools", default=",".join(DEFAULT_TOOLS), help="tool names in PHRQ order")
    parser.add_argument("--noise-rms-mm", type=float, default=0.25)
    parser.add_argument("--rot-noise-deg", type=float, default=0.05)
    parser.add_argument("--rate-hz", type=float, default=20.0, help="pose update rate")
    parser.add_argument("--frame-rate-hz", type=float, default=60.0, help="frame counter rate")
    parser.add_argument("--frame-start", type=int, default=0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--occlude", type=_occlusion, action="append", default=[], metavar="TOOL:START_S:END_S",
        help="hide TOOL during [START_S, END_S) of simulator time (repeatable)",
    )  # fmt: skip
    parser.add_argument("--dropout-probability", type=float, default=0.0, help="per tool and pose update")
    parser.add_argument("--exit-on-stdin-eof", action="store_true")
    parser.add_argument("-v", "--verbose", action="store_true")


def build_sim(args: argparse.Namespace) -> NDISim:
    model = args.model or ("vicra" if args.pty_link else "vega")
    return NDISim(
        tools=[t for t in args.tools.split(",") if t],
        noise_rms_mm=args.noise_rms_mm,
        rot_noise_deg=args.rot_noise_deg,
        rate_hz=args.rate_hz,
        frame_rate_hz=args.frame_rate_hz,
        model=model,
        firmware=args.firmware_string,
        occlusions=args.occlude,
        dropout_probability=args.dropout_probability,
        seed=args.seed,
        frame_start=args.frame_start,
    )


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING, stream=sys.stderr)
    try:
        sim = build_sim(args)
        transport: PtyTransport | TcpTransport
        if args.pty_link:
            transport = PtyTransport(sim, args.pty_link).start()
            print(f"ndi pty: {transport.slave_name}", flush=True)
        else:
            transport = TcpTransport(sim, *args.tcp).start()
            host, port = transport.address
            print(f"ndi tcp: {host}:{port}", flush=True)
    except (OSError, ValueError) as exc:
        print(f"ndi sim: {exc}", file=sys.stderr)
        return 2
    done = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        done.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    if args.exit_on_stdin_eof:
        threading.Thread(target=lambda: (sys.stdin.buffer.read(), done.set()), daemon=True).start()
    try:
        while not done.wait(0.5):
            pass
    finally:
        transport.stop()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m raess_sim.ndi", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))
