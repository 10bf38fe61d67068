"""Render the console against a fake host and save an SVG screenshot (linked from the README).

``python -m raess.console.make_screenshot [OUT.svg]`` (default: ``screenshot.svg`` next to this file).
Headless: needs no terminal.
"""

from __future__ import annotations

import asyncio
import sys
import tempfile
import time
from pathlib import Path

from raess.config import load_config
from raess.console.app import ConsoleApp
from raess.console.demo import FakeHost, sample_status

DEFAULT_OUT = Path(__file__).with_name("screenshot.svg")


async def _shoot(app: ConsoleApp, out: Path, timeout_s: float = 10.0) -> None:
    async with app.run_test(size=(160, 50)) as pilot:
        deadline = time.monotonic() + timeout_s
        while app.status is None:
            if time.monotonic() > deadline:
                raise TimeoutError("no status from the fake host")
            await pilot.pause(0.05)
        await pilot.pause(0.3)
        app.save_screenshot(out.name, str(out.parent))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else DEFAULT_OUT
    cfg = load_config()
    status = sample_status(cfg, "FOLLOW", profile="middle-turbinate")
    status["force"].update(magnitude=4.9, fz=4.8, zone="SLOW")
    with tempfile.TemporaryDirectory() as tmp:
        host = FakeHost(str(Path(tmp) / "operator.sock"), status, cfg)
        try:
            app = ConsoleApp(host.sock.path, config=cfg)
            asyncio.run(_shoot(app, out.resolve()))
        finally:
            host.close()
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
