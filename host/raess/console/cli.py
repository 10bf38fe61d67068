"""``raess console``: the operator console on a terminal.

``raess console --socket PATH [--world-control PATH] [--config PATH]``; the socket defaults to
``$RAESS_OPERATOR_SOCKET``. Exit status: 0 after ``q``, 2 on a usage or configuration error.
"""

from __future__ import annotations

import argparse
import os
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--socket",
        default=os.environ.get("RAESS_OPERATOR_SOCKET"),
        help="the host's operator socket (default: $RAESS_OPERATOR_SOCKET)",
    )
    parser.add_argument(
        "--world-control",
        default=os.environ.get("RAESS_WORLD_CONTROL"),
        help="the simulated world's control socket (simulation only: world panel, simulated pedals 1/2)",
    )
    parser.add_argument("--config", default=None, help="configuration file (default: config/raess.toml)")


def run(args: argparse.Namespace) -> int:
    from raess.config import ConfigError, load_config
    from raess.console.app import ConsoleApp

    if not args.socket:
        print("raess console: no operator socket (--socket PATH or $RAESS_OPERATOR_SOCKET)", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"raess console: {exc}", file=sys.stderr)
        return 2
    app = ConsoleApp(args.socket, args.world_control, config=cfg)
    result = app.run()
    return int(result or 0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="raess console", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
