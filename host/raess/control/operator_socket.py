"""The host's operator socket: JSON lines over a Unix stream socket (the console is its client).

A client sends ``{"cmd": "subscribe"}`` to receive ``{"status": {...}}`` lines at ~10 Hz, and commands,
each answered by one ``{"reply": ..., "ok": bool}`` line (possibly after the firmware acknowledged):

* ``inhibit`` {value: bool} — inhibit / allow following (the left pedal stays the dead-man)
* ``clean`` — start lens cleaning
* ``stop`` — operator stop (StopRequest to the firmware; not authenticated, always allowed)
* ``clear_stop`` {reason} — authenticated StopClearReq; the firmware refuses while unsafe
* ``profile`` {name} — select the tissue profile (authenticated ProfileCmd)
* ``set_param`` {name, value} — a firmware parameter (authenticated ConfigCmd), validated against the
  configuration schema first; the firmware's CmdAck (OK or the nack reason) is the reply
* ``strategy`` {d_ie_mm, theta_ie_deg} — the tracking strategy (paper 1 Table 3)
* ``load_path`` {file, registration?} — a planned path (``raess plan``'s path.json): checked, registered
  (CT -> robot: the session's fiducial registration, an explicit transform file, or the plan's own
  ``T_robot_ct``) and installed with the CT fixture; refused with the reason otherwise (nothing moves).
  Answered once installed; the left pedal then executes it (:mod:`raess.control.path_loading`)
* ``unload_path`` — back to following the instrument

Commands are queued and executed by the control loop between cycles, never concurrently with it.
"""

from __future__ import annotations

import contextlib
import json
import queue
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from raess.unix_listener import UnixListener


@dataclass
class Request:
    cmd: dict[str, Any]
    reply: Callable[[dict[str, Any]], None]


@dataclass
class OperatorSocket:
    path: str
    requests: queue.Queue[Request] = field(default_factory=queue.Queue)
    _subscribers: list[Any] = field(default_factory=list)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self._listener = UnixListener(self.path, self._serve, "operator-socket")

    def _serve(self, conn: socket.socket) -> None:
        f = conn.makefile("rwb", buffering=0)
        write_lock = threading.Lock()

        def send(obj: dict[str, Any]) -> None:
            with write_lock, contextlib.suppress(OSError):
                f.write((json.dumps(obj, default=str) + "\n").encode())

        try:
            for raw in f:
                try:
                    cmd = json.loads(raw)
                    if not isinstance(cmd, dict) or "cmd" not in cmd:
                        raise ValueError("expected an object with a 'cmd'")
                except ValueError as exc:
                    send({"ok": False, "reply": f"bad request: {exc}"})
                    continue
                if cmd["cmd"] == "subscribe":
                    with self._lock:
                        self._subscribers.append(send)
                    send({"ok": True, "reply": "subscribed"})
                    continue
                self.requests.put(Request(cmd, send))
        except OSError:
            pass
        finally:
            with self._lock:
                if send in self._subscribers:
                    self._subscribers.remove(send)
            conn.close()

    def publish(self, status: dict[str, Any]) -> None:
        with self._lock:
            subs = list(self._subscribers)
        for send in subs:
            send({"status": status})

    def pending(self) -> list[Request]:
        out = []
        while True:
            try:
                out.append(self.requests.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        self._listener.close()


class OperatorClient:
    """A client (the console, tests): ``call(cmd, **args)`` and a status stream."""

    def __init__(self, path: str, timeout: float = 10.0) -> None:
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.settimeout(timeout)
        self._sock.connect(path)
        self._f = self._sock.makefile("rwb", buffering=0)
        self.latest_status: dict[str, Any] | None = None

    def _read(self) -> dict[str, Any]:
        line = self._f.readline()
        if not line:
            raise ConnectionError("host closed the operator socket")
        msg = json.loads(line)
        if "status" in msg:
            self.latest_status = msg["status"]
        return msg

    def call(self, cmd: str, **kw: Any) -> dict[str, Any]:
        self._f.write((json.dumps({"cmd": cmd, **kw}) + "\n").encode())
        while True:
            msg = self._read()
            if "reply" in msg:
                return msg

    def next_status(self) -> dict[str, Any]:
        while True:
            msg = self._read()
            if "status" in msg:
                return msg["status"]

    def close(self) -> None:
        self._f.close()
        self._sock.close()
