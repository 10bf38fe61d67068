"""Drive a simulated tracker with the real scikit-surgerynditracker client, in its own process.

ndicapi holds the GIL during its calls and its TCP socket has no read timeout, so the tests run the
client here, as a subprocess with a timeout. Usage::

    python ndi_client.py CONFIG_JSON RESULT_PATH [--frames N] [--period S]

Writes a JSON result: the capture string, tool descriptions and every frame (port handles, frame
numbers, 4x4 matrices with NaN for missing tools, quality), or the exception that stopped it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("config")
    parser.add_argument("result")
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--period", type=float, default=0.05)
    args = parser.parse_args()
    result: dict[str, object] = {"frames": []}
    frames: list[dict[str, object]] = result["frames"]  # type: ignore[assignment]
    stage = "connect"
    try:
        from sksurgerynditracker.nditracker import NDITracker

        tracker = NDITracker(json.loads(args.config))
        result["capture"] = tracker._capture_string
        result["handles"] = tracker.get_tool_descriptions()[0]
        stage = "start"
        tracker.start_tracking()
        stage = "frames"
        for _ in range(args.frames):
            handles, _stamps, frame_numbers, tracking, quality = tracker.get_frame()
            frames.append(
                {
                    "handles": [int(h) for h in handles],
                    "frame": [float(f) for f in frame_numbers],
                    "tracking": [[[float(v) for v in row] for row in m] for m in tracking],
                    "quality": [float(q) for q in quality],
                }
            )
            time.sleep(args.period)
        stage = "stop"
        tracker.stop_tracking()
        stage = "close"
        tracker.close()
        result["ok"] = True
    except Exception as exc:
        result.update(ok=False, stage=stage, error=type(exc).__name__, message=str(exc), tb=traceback.format_exc())
    with open(args.result, "w", encoding="utf-8") as fh:
        json.dump(result, fh)
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
