"""Ground truth of the simulated UR5, appended and flushed line by line as it happens.

``ur5_truth.csv``: one row per controller cycle (125 / 500 Hz): controller time, the actual joint
positions and velocities, the servo set-point (RTDE ``target_q``), the actual TCP pose (UR pose, rotation
vector), robot mode, safety mode, safety/robot status bits, runtime state and motion mode.
``ur5_events.jsonl``: stop events, program start/stop, TCP changes (one JSON object a line).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import IO, Any

from raess_sim.ur5.controller import Event

TRUTH_FILE = "ur5_truth.csv"
EVENTS_FILE = "ur5_events.jsonl"
COLUMNS = (
    ["t"]
    + [f"q{i}" for i in range(6)]
    + [f"qd{i}" for i in range(6)]
    + [f"target_q{i}" for i in range(6)]
    + ["x", "y", "z", "rx", "ry", "rz"]
    + ["robot_mode", "safety_mode", "safety_status_bits", "robot_status_bits", "runtime_state", "motion"]
)


class Recorder:
    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._truth: IO[str] = open(self.dir / TRUTH_FILE, "a", buffering=1, encoding="utf-8")  # noqa: SIM115
        self._events: IO[str] = open(self.dir / EVENTS_FILE, "a", buffering=1, encoding="utf-8")  # noqa: SIM115
        if self._truth.tell() == 0:
            self._truth.write(",".join(COLUMNS) + "\n")

    def event(self, ev: Event) -> None:
        if not self._events.closed:
            self._events.write(json.dumps({"t": round(ev.t, 6), "event": ev.kind, "detail": ev.detail}) + "\n")

    def sample(self, snap: dict[str, Any], motion_mode: str) -> None:
        """One row from a controller snapshot (:meth:`URController.snapshot`)."""
        fields = [f"{snap['timestamp']:.6f}"]
        fields += [f"{x:.7f}" for x in snap["actual_q"]]
        fields += [f"{x:.6f}" for x in snap["actual_qd"]]
        fields += [f"{x:.7f}" for x in snap["target_q"]]
        fields += [f"{x:.7f}" for x in snap["actual_TCP_pose"]]
        fields += [
            str(snap["robot_mode"]),
            str(snap["safety_mode"]),
            str(snap["safety_status_bits"]),
            str(snap["robot_status_bits"]),
            str(snap["runtime_state"]),
            motion_mode,
        ]
        if not self._truth.closed:
            self._truth.write(",".join(fields) + "\n")

    def close(self) -> None:
        self._truth.close()
        self._events.close()
