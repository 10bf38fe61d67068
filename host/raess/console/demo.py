"""A fake host for tests and the screenshot: a real ``OperatorSocket`` publishing synthetic statuses.

``FakeHost`` publishes ``status`` (a dict the caller may edit under ``lock``) at ``rate_hz`` from a thread,
answers every request (recorded in ``received``) with ``replies[cmd]`` if set, else OK, and applies the
obvious effects (inhibit, stop, clear_stop, profile, strategy) to the status so the console sees them.
"""

from __future__ import annotations

import copy
import queue
import threading
import time
from typing import Any

from raess.config import Config, load_config
from raess.control.operator_socket import OperatorSocket


def sample_status(cfg: Config, mode: str = "FOLLOW", profile: str | None = None) -> dict[str, Any]:
    """A plausible status in the host's schema (following, in contact below ε_L)."""
    name = profile or cfg["firmware"]["default_profile"]
    prof = cfg.profile(name)
    return {
        "t": 1234.5,
        "mode": mode,
        "reason": {"FOLLOW": "pedal held, instrument tracked", "HOLD": "left pedal released"}.get(mode, ""),
        "inhibit": False,
        "robot": {"tcp_mm": [102.4, -401.7, 298.3], "speed_mm_s": 6.2, "safety_bits": 1, "safety": "NORMAL",
                  "fresh": True},
        "allowed": {
            "speed_mm_s": 12.5, "source": "position", "layer": "tracking",
            "limits": [
                {"source": "position", "layer": "tracking", "speed_mm_s": 12.5, "ratio": 0.86},
                {"source": "orientation", "layer": "tracking", "speed_mm_s": 20.0, "ratio": 0.41},
                {"source": "axis_line", "layer": "tracking", "speed_mm_s": 20.0, "ratio": 0.22},
                {"source": "force", "layer": "safety", "speed_mm_s": 20.0, "ratio": None},
            ],
        },
        "tracker": {"tools": {"instrument": True, "endoscope": True, "reference": True}, "rate_hz": 20.0,
                    "fresh": True, "error": None},
        "firmware": {"fresh": True, "state": "RUN", "reason": "", "latched": False, "permit": True,
                     "uptime_ms": 523_117, "rejected": 0, "fault_flags": 0, "mode": "NORMAL"},
        "force": {"fx": 0.31, "fy": -0.52, "fz": 1.12, "magnitude": 1.27, "zone": "FREE", "profile": name,
                  "eps_low_n": prof["eps_low_n"], "eps_high_n": prof["eps_high_n"]},
        "pedals": {"left": True, "right": False, "left_presses": 14, "right_presses": 2},
        "imu": {"accel": [0.02, -0.01, 9.81], "gyro": [0.001, 0.0, -0.002]},
        "strategy": {"d_ie_mm": cfg["tracking"]["d_ie_mm"], "theta_ie_deg": cfg["tracking"]["theta_ie_deg"]},
        "stats": {"cycles": 65_432, "deadline_misses": 0, "p99_compute_ms": 1.84},
        "events": [
            {"t": 1201.0, "kind": "mode", "text": "HOLD -> FOLLOW (left pedal pressed)"},
            {"t": 1230.2, "kind": "profile", "text": f"tissue profile {name}"},
        ],
    }  # fmt: skip


class FakeHost:
    def __init__(self, path: str, status: dict[str, Any], cfg: Config | None = None, rate_hz: float = 10.0) -> None:
        self.cfg = cfg if cfg is not None else load_config()
        self.status = status
        self.lock = threading.Lock()
        self.received: list[dict[str, Any]] = []
        self.replies: dict[str, dict[str, Any]] = {}
        self.publishing = threading.Event()
        self.publishing.set()
        self.period_s = 1.0 / rate_hz
        self.sock = OperatorSocket(path)
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._publish, name="fake-host-publish", daemon=True),
            threading.Thread(target=self._answer, name="fake-host-answer", daemon=True),
        ]
        for th in self._threads:
            th.start()

    def update(self, **changes: Any) -> None:
        """Replace top-level keys, or merge into a sub-dict with ``key={...}``."""
        with self.lock:
            for k, v in changes.items():
                if isinstance(v, dict) and isinstance(self.status.get(k), dict):
                    self.status[k].update(v)
                else:
                    self.status[k] = v

    def commands(self, name: str) -> list[dict[str, Any]]:
        with self.lock:
            return [c for c in self.received if c.get("cmd") == name]

    def _publish(self) -> None:
        while not self._stop.is_set():
            if self.publishing.is_set():
                with self.lock:
                    self.status["t"] = float(self.status.get("t", 0.0)) + self.period_s
                    snapshot = copy.deepcopy(self.status)
                self.sock.publish(snapshot)
            time.sleep(self.period_s)

    def _answer(self) -> None:
        while not self._stop.is_set():
            try:
                req = self.sock.requests.get(timeout=0.05)
            except queue.Empty:
                continue
            cmd = req.cmd
            with self.lock:
                self.received.append(cmd)
                reply = self.replies.get(cmd["cmd"], {"ok": True, "reply": "OK"})
                if reply.get("ok"):
                    self._apply(cmd)
            req.reply(reply)

    def _apply(self, cmd: dict[str, Any]) -> None:
        s, name = self.status, cmd["cmd"]
        if name == "inhibit":
            s["inhibit"] = bool(cmd.get("value"))
        elif name == "stop":
            s.update(mode="STOPPED", reason="operator stop")
            s["firmware"].update(state="STOPPED", reason="OPERATOR_STOP", latched=True, permit=False)
        elif name == "clear_stop":
            s.update(mode="HOLD", reason="stop cleared")
            s["firmware"].update(state="RUN", reason="", latched=False, permit=True)
        elif name == "profile":
            prof = self.cfg.profile(str(cmd.get("name")))
            s["force"].update(profile=prof["name"], eps_low_n=prof["eps_low_n"], eps_high_n=prof["eps_high_n"])
        elif name == "strategy":
            s["strategy"] = {"d_ie_mm": cmd.get("d_ie_mm"), "theta_ie_deg": cmd.get("theta_ie_deg")}
        elif name == "clean":
            s.update(mode="CLEANING", reason="lens cleaning")

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(1.0)
        self.sock.close()
