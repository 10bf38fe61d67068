"""The console's connections: a status subscription read by a background thread, and one-shot commands.

Commands each use their own short connection so that a STOP is never queued behind a slower command
(``set_param`` waits for the firmware's acknowledgement) on a shared socket.
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
from collections.abc import Callable
from typing import Any

from raess.control.operator_socket import OperatorClient

StatusCallback = Callable[[dict[str, Any]], None]
LinkCallback = Callable[[bool, str], None]


class StatusReader:
    """Subscribe to the host's status stream and hand each status to ``on_status``; reconnect on loss.

    ``on_link(up, detail)`` is called on each (re)connection and disconnection. Both callbacks run on the
    reader's thread.
    """

    def __init__(
        self,
        path: str,
        on_status: StatusCallback,
        on_link: LinkCallback,
        read_timeout_s: float = 2.0,
        retry_s: float = 0.5,
    ) -> None:
        self.path = path
        self.on_status = on_status
        self.on_link = on_link
        self.read_timeout_s = read_timeout_s
        self.retry_s = retry_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="console-status", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, join_s: float = 0.5) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(join_s)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                client = OperatorClient(self.path, timeout=self.read_timeout_s)
            except OSError as exc:
                self.on_link(False, f"cannot connect to {self.path}: {exc.strerror or exc}")
                self._stop.wait(self.retry_s)
                continue
            try:
                client.call("subscribe")
                self.on_link(True, f"subscribed to {self.path}")
                while not self._stop.is_set():
                    self.on_status(client.next_status())
            except (OSError, ValueError) as exc:  # timeout, host gone, garbled line
                self.on_link(False, f"status stream lost: {exc}")
            finally:
                with contextlib.suppress(OSError):
                    client.close()
            self._stop.wait(self.retry_s)


def send_command(path: str, cmd: str, timeout_s: float = 5.0, **kw: Any) -> dict[str, Any]:
    """One command on its own connection; the host's reply, or ``ok: false`` with why it was not answered."""
    try:
        client = OperatorClient(path, timeout=timeout_s)
    except OSError as exc:
        return {"ok": False, "reply": f"not sent: cannot connect to the host ({exc.strerror or exc})"}
    try:
        msg = client.call(cmd, **kw)
    except (OSError, ValueError) as exc:
        return {"ok": False, "reply": f"no reply from the host: {exc}"}
    finally:
        with contextlib.suppress(OSError):
            client.close()
    return {"ok": bool(msg.get("ok")), "reply": str(msg.get("reply", ""))}


def world_call(path: str, cmd: str, timeout_s: float = 2.0, **kw: Any) -> dict[str, Any]:
    """A request to the simulated world's control socket (simulation only; JSON lines, one reply per line).

    Returns the world's reply, ``{"ok": true, "result": ...}`` or ``{"ok": false, "error": ...}``.
    """
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
            sock.settimeout(timeout_s)
            sock.connect(path)
            with sock.makefile("rwb", buffering=0) as f:
                f.write((json.dumps({"cmd": cmd, **kw}) + "\n").encode())
                line = f.readline()
    except OSError as exc:
        return {"ok": False, "error": f"world control {path}: {exc.strerror or exc}"}
    try:
        reply = json.loads(line)
    except ValueError:
        return {"ok": False, "error": f"world control: bad reply {line[:80]!r}"}
    return reply if isinstance(reply, dict) else {"ok": False, "error": f"world control: bad reply {reply!r}"}
