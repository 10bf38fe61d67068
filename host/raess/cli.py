"""``raess`` command line: one entry point for the host, the bus tools and the simulators."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from raess import __doc__ as package_doc


def _fmt_signals(signals: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in signals.items() if not k.startswith("E2E_"))


def cmd_bus_monitor(args: argparse.Namespace) -> int:
    from raess.bus import BusSpecError, Link, Received, open_bus
    from raess.config import load_config
    from raess.session import Session

    try:
        bus = open_bus(args.spec)
    except BusSpecError as exc:
        print(f"raess bus monitor: {exc}", file=sys.stderr)
        return 2
    session = Session.create(args.session_root) if args.record else None
    link = Link(bus, load_config(args.config), session=session)
    t_end = time.monotonic() + args.duration if args.duration else None
    shown = 0
    try:
        while (t_end is None or time.monotonic() < t_end) and (not args.count or shown < args.count):
            r = link.poll(0.1)
            if r is None:
                continue
            shown += 1
            if isinstance(r, Received):
                line = f"{r.rx_time:12.3f} {r.frame_id:03X} {r.name:<14} {r.status.value:<13} {_fmt_signals(r.signals)}"
            else:
                line = f"{time.monotonic():12.3f} {r.frame_id:03X} {'REJECTED':<14} {r.reason}"
            print(line, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
        if session:
            session.close()
            print(f"recorded to {session.dir}", file=sys.stderr)
    return 0


def cmd_bus_replay(args: argparse.Namespace) -> int:
    from raess.replay import decode_log

    try:
        for msg, name, signals in decode_log(args.log):
            body = _fmt_signals(signals) if isinstance(signals, dict) else f"!! {signals}"
            print(f"{msg.timestamp:17.6f} {msg.arbitration_id:03X} {name:<14} {body}")
    except BrokenPipeError:  # the reader went away (``| head``): nothing left to say
        sys.stderr.close()
        return 0
    except (OSError, ValueError) as exc:
        print(f"raess bus replay: {args.log}: {exc}", file=sys.stderr)
        return 2
    return 0


def cmd_key_new(args: argparse.Namespace) -> int:
    from raess.secoc import KeyFileError, write_key

    try:
        dk = write_key(args.path)
    except KeyFileError as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"{dk.path}: a new provisioned device key (mode 0600). Build the firmware with")
    print(f"  make -C firmware avr PRODUCTION=1 KEY_FILE={dk.path.resolve()}")
    print("and point security.key_file of the host's configuration at it.")
    return 0


def cmd_config_check(args: argparse.Namespace) -> int:
    from raess.config import ConfigError, firmware_parameters, load_config

    try:
        cfg = load_config(args.path)
        params = firmware_parameters(cfg)
    except ConfigError as exc:
        print(exc, file=sys.stderr)
        return 2
    print(f"{cfg.source}: valid; {len(cfg['tissue'])} tissue profiles, {len(params)} firmware parameters")
    for p in params:
        print(f"  {p.param_id:2d} {p.name:<20} {p.value:>10} {p.unit:<3} ({p.key})")
    return 0


def cmd_run_or(args: argparse.Namespace) -> int:
    from raess.runner import run_or

    return run_or(args.duration, args.session_root)


def cmd_bench(args: argparse.Namespace) -> int:
    from raess.bench import main as bench_main

    return bench_main(args.names)


# simulators: (subcommand, module with add_arguments(parser) and run(args) -> int, help)
SIMULATORS = [
    ("all", "raess_sim.world.cli", "the whole simulated OR: world, UR5, NDI tracker, sim-I/O, firmware"),
    ("ur5", "raess_sim.ur5.cli", "UR5 over RTDE, dashboard and script ports"),
    ("ndi", "raess_sim.ndi.cli", "NDI tracker over the Combined API (Polaris Vicra on a pty, Vega over TCP)"),
]


def _sim_module(name: str):
    import importlib

    return importlib.import_module(name)


def cmd_run(args: argparse.Namespace) -> int:
    from raess.scenarios.runner import run_scenario

    out = run_scenario(args.scenario, Path(args.report) if args.report else None, args.quick, args.session_root)
    print(f"report: {out}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from raess.scenarios.report import ReportError, make_report

    try:
        summary = make_report(Path(args.session), Path(args.out or Path(args.session) / "report"))
    except (ReportError, OSError) as exc:
        print(f"raess report: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=1))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="raess", description=(package_doc or "").strip())
    sub = ap.add_subparsers(dest="command", required=True)

    bus = sub.add_parser("bus", help="bus tools").add_subparsers(dest="bus_command", required=True)
    mon = bus.add_parser("monitor", help="print decoded frames live")
    mon.add_argument("spec", help="slcan:/dev/pts/N?baud=500000&bitrate=500000 | socketcan:vcan0 | virtual:name")
    mon.add_argument("--count", type=int, default=0, help="stop after N frames")
    mon.add_argument("--duration", type=float, default=0.0, help="stop after S seconds")
    mon.add_argument("--record", action="store_true", help="record to a session directory")
    mon.add_argument("--session-root", default="sessions")
    mon.add_argument("--config", default=None)
    mon.set_defaults(func=cmd_bus_monitor)
    rep = bus.add_parser("replay", help="decode a recorded bus log")
    rep.add_argument("log")
    rep.set_defaults(func=cmd_bus_replay)

    run = sub.add_parser("run-or", help="start the simulated operating room and watch it (make run)")
    run.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C on a terminal)")
    run.add_argument("--session-root", default="sessions")
    run.set_defaults(func=cmd_run_or)

    sim = sub.add_parser("sim", help="the simulated operating room").add_subparsers(dest="sim_command", required=True)
    for name, module, text in SIMULATORS:
        sp = sim.add_parser(name, help=text)
        _sim_module(module).add_arguments(sp)
        sp.set_defaults(func=_sim_module(module).run)

    from raess.scenarios.runner import SCENARIOS

    runp = sub.add_parser("run", help="run a paper scenario on the simulated OR, headless, and report it")
    runp.add_argument("--scenario", choices=sorted(SCENARIOS), required=True)
    runp.add_argument("--report", default=None, help="report directory (default: SESSION/report)")
    runp.add_argument("--quick", action="store_true", help="the short form (CI)")
    runp.add_argument("--session-root", default="sessions")
    runp.set_defaults(func=cmd_run)
    rep2 = sub.add_parser("report", help="compute a scenario report from a recorded session")
    rep2.add_argument("session")
    rep2.add_argument("--out", default=None)
    rep2.set_defaults(func=cmd_report)

    plan = sub.add_parser("plan", help="plan an endoscope path on a CT (paper 2) and render the fly-through")
    _sim_module("raess.planning.cli").add_arguments(plan)
    plan.set_defaults(func=_sim_module("raess.planning.cli").run)
    console = sub.add_parser("console", help="the operator console (terminal UI) on a running host")
    _sim_module("raess.console.cli").add_arguments(console)
    console.set_defaults(func=_sim_module("raess.console.cli").run)

    soak = sub.add_parser("soak", help="the whole simulated OR, round after round: stops, heartbeat gaps, cycles")
    _sim_module("raess.soak").add_arguments(soak)
    soak.set_defaults(func=_sim_module("raess.soak").run)

    bench = sub.add_parser("bench", help="benchmarks with ratios against baselines (make bench)")
    bench.add_argument("names", nargs="*", help="which benchmarks (default: all)")
    bench.set_defaults(func=cmd_bench)

    cfg = sub.add_parser("config", help="configuration tools").add_subparsers(dest="config_command", required=True)
    chk = cfg.add_parser("check", help="validate a configuration file")
    chk.add_argument("path", nargs="?", default=None)
    chk.set_defaults(func=cmd_config_check)
    key = sub.add_parser("key", help="device keys for authenticated commands").add_subparsers(
        dest="key_command", required=True
    )
    new = key.add_parser("new", help="make a per-device key file (never overwrites one)")
    new.add_argument("path")
    new.set_defaults(func=cmd_key_new)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
