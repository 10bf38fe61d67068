"""``raess sim all`` arguments (wired into the ``raess`` command line)."""

from __future__ import annotations

import argparse
from datetime import UTC, datetime
from pathlib import Path

from raess_sim.world.scenarios import SCENARIOS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--run-dir", type=Path, default=None, help="default: sessions/<UTC time>-world")
    parser.add_argument("--host", default=None, help="robot (and Vega) loopback address; default config robot.host")
    parser.add_argument("--version", choices=["3.15", "5.11"], default=None, help="default config robot.controller")
    parser.add_argument("--tracker", choices=["vicra", "vega"], default=None, help="default config tracker.model")
    parser.add_argument("--firmware-bus", default="pty", help="pty (SLCAN) or can:IFACE (SocketCAN)")
    parser.add_argument("--firmware", choices=["native", "avr"], default="native",
                        help="the native firmware process, or the ATmega328P image in simavr")  # fmt: skip
    parser.add_argument("--lockstep", action="store_true", help="the world steps the firmware's clock")
    parser.add_argument("--scenario", choices=sorted(SCENARIOS), default="idle")
    parser.add_argument("--duration", type=float, default=None, help="seconds, then stop (default: until signalled)")
    parser.add_argument("--config", default=None)
    parser.add_argument("--phantom-ct", default=None, help="build the phantom from this CT (so planned paths agree)")
    parser.add_argument("--camera-seed", type=int, default=0, help="tracker placement (0: the default)")
    parser.add_argument("--phantom-ct-start", default=None, help="CT voxel X,Y,Z placed at the world's nostril")


def _triple(text: str) -> tuple[float, float, float]:
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"raess sim all: expected X,Y,Z, got {text!r}") from None
    return x, y, z


def run(args: argparse.Namespace) -> int:
    from raess.config import load_config

    from raess_sim.world.runner import WorldConfig, main

    cfg = load_config(args.config)
    run_dir = args.run_dir or Path(cfg["session"]["root"]) / (datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ") + "-world")
    return main(
        WorldConfig(
            run_dir=run_dir,
            robot_host=args.host or cfg["robot"]["host"],
            controller=args.version or cfg["robot"]["controller"],
            tracker=args.tracker or cfg["tracker"]["model"],
            firmware_bus=args.firmware_bus,
            lockstep=args.lockstep,
            scenario=args.scenario,
            duration=args.duration,
            config_path=args.config,
            phantom_ct=args.phantom_ct,
            camera_seed=args.camera_seed,
            firmware_target=args.firmware,
            phantom_ct_start=tuple(float(v) for v in args.phantom_ct_start.split(","))
            if args.phantom_ct_start
            else None,
        )
    )
