"""A Unix-domain stream listener serving each connection in its own thread (operator and world sockets)."""

from __future__ import annotations

import contextlib
import os
import socket
import threading
from collections.abc import Callable

from raess.sockpath import release


class UnixListener:
    def __init__(self, path: str, serve: Callable[[socket.socket], None], name: str) -> None:
        self.path = path
        self._serve = serve
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.bind(path)
        self._sock.listen(4)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._accept, name=name, daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        self._sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except (TimeoutError, OSError):
                continue
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def close(self) -> None:
        self._stop.set()
        self._sock.close()
        self._thread.join(2)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        with contextlib.suppress(OSError):
            release(self.path)
