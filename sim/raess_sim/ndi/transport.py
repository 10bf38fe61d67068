"""Links that serve a :class:`~raess_sim.ndi.device.NDISim`: a pty (Polaris Vicra, serial) and TCP (Vega).

Each transport runs in its own thread; :meth:`stop` (or leaving the ``with`` block) closes everything.

Pty (docs/protocols.md, NDI Combined API: ``tcsendbreak`` is a no-op on a pty): the master is served;
the slave is kept open so the link survives hosts opening and closing it, set raw, and optionally
symlinked. The master runs in packet mode (TIOCPKT) so a host's ``tcflush`` on the slave
(ndicapi flushes before every command) drops any half-received line. COMM's baud change is a no-op.
One protocol session persists across host opens, as on a real serial device.

TCP: binds loopback addresses only (docs/architecture.md), one thread and one protocol session per
connection, at most ``max_clients`` at once; a vanished client only ends its own thread.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import ipaddress
import logging
import os
import select
import socket
import struct
import termios
import threading
import time
import tty
from pathlib import Path
from types import TracebackType
from typing import Self

from raess_sim.ndi.device import NDISim
from raess_sim.ndi.framing import LineFramer
from raess_sim.ndi.session import Session

log = logging.getLogger(__name__)


def _respond(session: Session, framer: LineFramer, data: bytes) -> list[bytes]:
    return [
        session.overlong() if line is None else session.handle_line(line)
        for line in framer.feed(data, time.monotonic())
    ]


class _Transport:
    def __init__(self, sim: NDISim) -> None:
        self.sim = sim
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._silent_until = 0.0  # a pulled cable (fault hook): nothing arrives, nothing goes back

    def disconnect(self, seconds: float) -> None:
        """The cable is pulled for ``seconds``: requests are lost and nothing is answered."""
        if not (0.0 < seconds <= 3600.0):
            raise ValueError(f"disconnect seconds must be in (0, 3600], got {seconds}")
        self._silent_until = time.monotonic() + seconds

    @property
    def disconnected(self) -> bool:
        return time.monotonic() < self._silent_until

    def _spawn(self, target: object, *args: object, name: str) -> None:
        thread = threading.Thread(target=target, args=args, name=name, daemon=True)  # type: ignore[arg-type]
        self._threads.append(thread)
        thread.start()

    def start(self) -> Self:
        raise NotImplementedError

    def stop(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.stop()


class PtyTransport(_Transport):
    """Serve ``sim`` on a new pty; ``link`` (optional) becomes a symlink to the slave."""

    def __init__(self, sim: NDISim, link: str | os.PathLike[str] | None = None) -> None:
        super().__init__(sim)
        self.link = Path(link) if link is not None else None
        self.master = -1
        self.slave = -1
        self.slave_name = ""
        self._wake_r, self._wake_w = -1, -1

    def start(self) -> Self:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.slave_name = os.ttyname(self.slave)
        termios.tcflush(self.slave, termios.TCIOFLUSH)
        fcntl.ioctl(self.master, termios.TIOCPKT, struct.pack("i", 1))
        os.set_blocking(self.master, False)
        if self.link is not None:
            tmp = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link)
        self._wake_r, self._wake_w = os.pipe()
        self._spawn(self._run, name=f"ndi-pty {self.slave_name}")
        return self

    def _write(self, data: bytes) -> None:
        flushed = False
        while data and not self._stop.is_set():
            try:
                n = os.write(self.master, data)
                data = data[n:]
            except BlockingIOError:
                if flushed:
                    log.warning("ndi pty: host is not reading; dropped %d reply bytes", len(data))
                    return
                termios.tcflush(self.slave, termios.TCIFLUSH)  # drop stale unread replies
                flushed = True
            except OSError as exc:
                log.warning("ndi pty: write failed: %s", exc)
                return

    def _run(self) -> None:
        session, framer = Session(self.sim), LineFramer()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master, self._wake_r], [], [], 0.5)
            if self._wake_r in ready:
                break
            if self.master not in ready:
                continue
            try:
                packet = os.read(self.master, 4096)
            except BlockingIOError:
                continue
            except OSError as exc:
                if exc.errno != errno.EIO:
                    log.warning("ndi pty: read failed: %s", exc)
                time.sleep(0.05)
                continue
            if not packet or self.disconnected:
                continue
            if packet[0] != 0:  # TIOCPKT status byte
                if packet[0] & (termios.TIOCPKT_FLUSHREAD | termios.TIOCPKT_FLUSHWRITE):
                    framer.reset()
                continue
            for reply in _respond(session, framer, packet[1:]):
                self._write(reply)

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        if self._wake_w >= 0:
            os.write(self._wake_w, b"x")
        for thread in self._threads:
            thread.join(timeout=5)
        if self.link is not None and self.link.is_symlink() and os.readlink(self.link) == self.slave_name:
            self.link.unlink()
        for fd in (self.master, self.slave, self._wake_r, self._wake_w):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)


class TcpTransport(_Transport):
    """Serve ``sim`` on ``host:port`` (loopback only; port 0 picks a free one, see :attr:`address`)."""

    def __init__(self, sim: NDISim, host: str = "127.0.0.1", port: int = 8765, *, max_clients: int = 4) -> None:
        super().__init__(sim)
        if not ipaddress.ip_address(host).is_loopback:
            raise ValueError(f"the NDI simulator binds loopback addresses only, not {host}")
        self.host, self.port, self.max_clients = host, port, max_clients
        self._listener: socket.socket | None = None
        self._conns: set[socket.socket] = set()
        self._lock = threading.Lock()

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    def start(self) -> Self:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.host, self.port))
        sock.listen(8)
        self.port = sock.getsockname()[1]
        self._listener = sock
        self._spawn(self._accept, name=f"ndi-tcp {self.host}:{self.port}")
        return self

    def _accept(self) -> None:
        assert self._listener is not None
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._listener], [], [], 0.5)
                if not ready:
                    continue
                conn, peer = self._listener.accept()
            except OSError:
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            with self._lock:
                self._threads = [t for t in self._threads if t.is_alive()]
                full = len(self._conns) >= self.max_clients
                if not full:
                    self._conns.add(conn)
            if full:
                log.warning("ndi tcp: refusing %s: %d clients already", peer, self.max_clients)
                conn.close()
                continue
            self._spawn(self._serve, conn, name=f"ndi-tcp client {peer}")

    def _serve(self, conn: socket.socket) -> None:
        session, framer = Session(self.sim), LineFramer()
        try:
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(5.0)  # bounds sendall to a client that stopped reading
            while not self._stop.is_set():
                ready, _, _ = select.select([conn], [], [], 0.5)
                if not ready:
                    continue
                data = conn.recv(4096)
                if not data:
                    return
                if self.disconnected:
                    continue
                for reply in _respond(session, framer, data):
                    conn.sendall(reply)
        except OSError as exc:
            log.info("ndi tcp: client dropped: %s", exc)
        finally:
            with self._lock:
                self._conns.discard(conn)
            conn.close()

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        if self._listener is not None:
            self._listener.close()
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
        for thread in list(self._threads):
            thread.join(timeout=5)
