"""A small threaded TCP server for the simulator's ports: one accept thread, one thread per client.

Sends never block the caller (``MSG_DONTWAIT``); bytes the kernel does not take are queued, and a client
whose queue grows past ``max_backlog`` is disconnected, as the UR controller drops an RTDE client that does
not read ("the connection is closed by the robot controller when the receive buffer overflows").
Servers bind to loopback addresses only.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import socket
import threading
from collections.abc import Callable

log = logging.getLogger(__name__)


def check_loopback(host: str) -> None:
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{host}: the simulator binds to loopback addresses (127.0.0.0/8) only")


class Client:
    """One accepted connection."""

    def __init__(self, sock: socket.socket, peer: tuple[str, int], max_backlog: int) -> None:
        self.sock = sock
        self.peer = peer
        self.max_backlog = max_backlog
        self.closed = threading.Event()
        self._send_lock = threading.Lock()
        self._pending = b""
        # A second handle on the same socket with timeout 0: sends never wait (the timeout of ``sock``,
        # used by the reader, would make Python poll before every send).
        self._tx = sock.dup()
        self._tx.setblocking(False)

    def send(self, data: bytes) -> bool:
        """Queue and push bytes without blocking; False (and closed) if the client is gone or too slow."""
        if self.closed.is_set():
            return False
        with self._send_lock:
            buf = self._pending + data
            try:
                while buf:
                    n = self._tx.send(buf, socket.MSG_DONTWAIT)
                    buf = buf[n:]
            except BlockingIOError:
                pass
            except OSError:
                self.close()
                return False
            self._pending = buf
            if len(buf) > self.max_backlog:
                log.warning("client %s does not read; disconnecting", self.peer)
                self.close()
                return False
        return True

    def close(self) -> None:
        if not self.closed.is_set():
            self.closed.set()
            with contextlib.suppress(OSError):
                self.sock.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                self.sock.close()
            with contextlib.suppress(OSError):
                self._tx.close()


class TcpServer:
    """Listen on (host, port); run ``handler(client)`` in a thread per client until it returns."""

    def __init__(
        self,
        host: str,
        port: int,
        handler: Callable[[Client], None],
        name: str,
        *,
        max_backlog: int = 1 << 20,
    ) -> None:
        check_loopback(host)
        self.host, self.port, self.name = host, port, name
        self._handler = handler
        self._max_backlog = max_backlog
        self._stop = threading.Event()
        self._lsock: socket.socket | None = None
        self._accept_thread: threading.Thread | None = None
        self._clients: dict[Client, threading.Thread] = {}
        self._lock = threading.Lock()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def start(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((self.host, self.port))
        except OSError:
            s.close()
            raise
        s.listen(8)
        s.settimeout(0.1)
        self._lsock = s
        self._accept_thread = threading.Thread(target=self._accept_loop, name=f"{self.name}-accept", daemon=True)
        self._accept_thread.start()

    def _accept_loop(self) -> None:
        assert self._lsock is not None
        while not self._stop.is_set():
            try:
                sock, peer = self._lsock.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(0.1)
            client = Client(sock, peer, self._max_backlog)
            th = threading.Thread(target=self._run_client, args=(client,), name=f"{self.name}-client", daemon=True)
            with self._lock:
                self._clients = {c: t for c, t in self._clients.items() if t.is_alive()}
                self._clients[client] = th
            th.start()

    def _run_client(self, client: Client) -> None:
        try:
            self._handler(client)
        except Exception:  # a bad client must never take the server down
            log.exception("%s: client %s handler failed", self.name, client.peer)
        finally:
            client.close()

    def clients(self) -> list[Client]:
        with self._lock:
            return [c for c in self._clients if not c.closed.is_set()]

    def stop(self) -> None:
        self._stop.set()
        if self._lsock is not None:
            with contextlib.suppress(OSError):
                self._lsock.close()
        if self._accept_thread is not None:
            self._accept_thread.join(2.0)
        with self._lock:
            items = list(self._clients.items())
        for c, _ in items:
            c.close()
        for _, t in items:
            t.join(2.0)


def recv_some(client: Client, stopping: Callable[[], bool], n: int = 65536) -> bytes | None:
    """Wait for bytes; None when the peer closed, the server stops or the socket fails."""
    while not stopping() and not client.closed.is_set():
        try:
            data = client.sock.recv(n)
        except TimeoutError:
            continue
        except OSError:
            return None
        return data or None
    return None
