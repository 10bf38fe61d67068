"""The world's control socket: JSON lines over a Unix stream socket, for tests, scenarios and the console.

One request per line, one reply per line: ``{"cmd": "pedal", "which": "left", "pressed": true}`` ->
``{"ok": true}``; errors come back as ``{"ok": false, "error": "..."}`` and never stop the world.
Commands: ``status``, ``pedal``, ``force`` (extra force on the sensor, N, or null), ``occlude`` (tool,
seconds), ``scenario`` (name), ``estop``, ``protective_stop``, ``shutdown``.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Callable
from typing import Any

from raess.unix_listener import UnixListener

Handler = Callable[[dict[str, Any]], Any]


class ControlServer:
    def __init__(self, path: str, handlers: dict[str, Handler]) -> None:
        self.path = path
        self.handlers = handlers
        self._listener = UnixListener(path, self._serve, "world-control")

    def _serve(self, conn: socket.socket) -> None:
        with conn, conn.makefile("rwb", buffering=0) as f:
            for raw in f:
                try:
                    req = json.loads(raw)
                    handler = self.handlers.get(req.get("cmd")) if isinstance(req, dict) else None
                    if handler is None:
                        raise ValueError(f"unknown command {req!r}; have {sorted(self.handlers)}")
                    reply: dict[str, Any] = {"ok": True, "result": handler(req)}
                except Exception as exc:
                    reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
                try:
                    f.write((json.dumps(reply, default=str) + "\n").encode())
                except OSError:
                    return

    def close(self) -> None:
        self._listener.close()


class ControlClient:
    """A client of the world's control socket (tests, the console)."""

    def __init__(self, path: str, timeout: float = 5.0) -> None:
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.settimeout(timeout)
        self._sock.connect(path)
        self._f = self._sock.makefile("rwb", buffering=0)

    def call(self, cmd: str, **kw: Any) -> Any:
        self._f.write((json.dumps({"cmd": cmd, **kw}) + "\n").encode())
        reply = json.loads(self._f.readline())
        if not reply.get("ok"):
            raise RuntimeError(f"world refused {cmd}: {reply.get('error')}")
        return reply.get("result")

    def close(self) -> None:
        self._f.close()
        self._sock.close()
