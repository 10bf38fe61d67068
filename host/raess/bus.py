"""The host's bus layer: one function opens any transport, one class speaks the catalogue over it.

``open_bus(spec)`` turns a spec into a python-can Bus:

* ``slcan:/dev/pts/N?baud=500000&bitrate=500000`` -- SLCAN on a serial line or pty (``baud`` is the serial
  baud rate, ``bitrate`` the CAN bitrate announced with ``S6``; see docs/protocols.md, SLCAN);
* ``socketcan:vcan0`` -- Linux SocketCAN (``?ids=0x10,0x100`` filters in the kernel);
* ``virtual:name`` -- python-can's in-process virtual bus (tests).

:class:`Link` encodes/decodes with cantools from ``protocol/raess.dbc``, stamps and checks E2E per message,
judges freshness from the sender's clock (:mod:`raess.freshness`) and records every frame, sent or
received, to the session's candump log.
"""

from __future__ import annotations

import collections
import select
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

import can
from can.exceptions import error_check
from can.interfaces.slcan import slcanBus

from raess import e2e, secoc
from raess.codec import Codec
from raess.config import Config, load_config
from raess.freshness import SenderClock
from raess.paths import repo_root
from raess.protocol import ProtocolError, auth_message, is_authenticated
from raess.session import Session

# frames that carry their sender's uptime (ms), by message name -> signal
UPTIME_SIGNALS = {"SafetyState": "UptimeMs", "FwStatus": "UptimeMs", "HostHeartbeat": "HostUptimeMs"}


class BusSpecError(ValueError):
    """A bus spec that cannot be opened; the message says which part is wrong."""


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``'slcan:/dev/pts/3?baud=500000&bitrate=500000'`` -> ``('slcan', {python-can kwargs})``."""
    kind, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise BusSpecError(
            f"bus spec {spec!r}: expected KIND:CHANNEL (slcan:/dev/pts/N, socketcan:vcan0, virtual:name)"
        )
    parts = urlsplit(rest)
    query = {k: v[-1] for k, v in parse_qs(parts.query, strict_parsing=False).items()}
    channel = parts.path if not parts.scheme else rest.split("?", 1)[0]

    def as_int(key: str, default: int) -> int:
        try:
            return int(query.pop(key, default))
        except ValueError:
            raise BusSpecError(f"bus spec {spec!r}: {key}={query.get(key)!r} is not an integer") from None

    if kind == "slcan":
        kwargs: dict[str, Any] = {
            "channel": channel,
            "tty_baudrate": as_int("baud", 500000),
            "bitrate": as_int("bitrate", 500000),
            "sleep_after_open": 0,
        }
    elif kind == "socketcan":
        kwargs = {"channel": channel}
        if "ids" in query:
            # kernel-side filtering: the socket receives only these standard IDs (a slow reader keeps up)
            try:
                ids = [int(x, 0) for x in query.pop("ids").split(",") if x]
            except ValueError:
                raise BusSpecError(f"bus spec {spec!r}: ids must be comma-separated integers (0x10,0x90)") from None
            kwargs["can_filters"] = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]
    elif kind == "virtual":
        kwargs = {"channel": channel, "receive_own_messages": False}
    else:
        raise BusSpecError(f"bus spec {spec!r}: unknown kind {kind!r} (slcan, socketcan, virtual)")
    if query:
        raise BusSpecError(f"bus spec {spec!r}: unknown option(s) {sorted(query)}")
    if not channel:
        raise BusSpecError(f"bus spec {spec!r}: no channel")
    return kind, kwargs


class SlcanBus(slcanBus):
    """python-can's SLCAN bus, reading what has arrived in one call.

    Its own ``_read`` takes the serial port one byte per call and, with nothing waiting, blocks for the
    port's timeout (1 ms) even for ``recv(0)``: measured in the host loop, 3.7 ms of every 8 ms cycle went
    to draining the firmware's ~430 frames/s. Here a poll returns at once, and a timed receive waits on
    the port's file descriptor.
    """

    def _read(self, timeout: float | None) -> str | None:
        port = self.serialPortOrig
        deadline = None if timeout is None else time.monotonic() + timeout
        with error_check("Could not read from serial device"):
            while True:
                for i, b in enumerate(self._buffer):
                    if b in (0x0D, 0x07):  # OK (CR) or ERROR (BEL) ends a reply or a frame line
                        line = bytes(self._buffer[: i + 1]).decode(errors="replace")
                        del self._buffer[: i + 1]
                        return line
                waiting = port.in_waiting
                if waiting:
                    self._buffer.extend(port.read(waiting))
                    continue
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                select.select([port.fileno()], [], [], left)


def open_bus(spec: str) -> can.BusABC:
    kind, kwargs = parse_spec(spec)
    try:
        if kind == "slcan":
            return SlcanBus(**kwargs)
        return can.Bus(interface=kind, **kwargs)
    except (OSError, can.CanError, ValueError) as exc:
        raise BusSpecError(f"cannot open {spec!r}: {exc}") from exc


@dataclass(frozen=True)
class Received:
    """A received catalogue frame after its E2E check."""

    name: str
    frame_id: int
    signals: dict[str, Any]
    status: e2e.Status
    state: e2e.ReceiverState
    rx_time: float  # host monotonic clock at receipt (not an age!)
    send_time_s: float | None  # sender's clock at sending, or the conservative bound (freshness module)

    @property
    def usable(self) -> bool:
        return self.status is e2e.Status.OK and self.state is e2e.ReceiverState.VALID


@dataclass
class Rejected:
    """A frame that was not accepted, with the reason (recorded as an event)."""

    frame_id: int
    data: bytes
    reason: str


class Link:
    """The catalogue spoken over one python-can Bus, from the point of view of node ``node``."""

    def __init__(
        self,
        bus: can.BusABC,
        cfg: Config | None = None,
        *,
        node: str = "HOST",
        session: Session | None = None,
        clock: Callable[[], float] = time.monotonic,
        key: secoc.DeviceKey | None = None,
    ) -> None:
        self.bus = bus
        self.cfg = cfg or load_config()
        self.node = node
        self.session = session
        self.clock = clock
        self.codec = Codec()
        e = self.cfg["e2e"]
        self._sm_args = {k: e[k] for k in ("window_size", "min_ok_init", "min_ok_invalid", "max_error_valid")}
        self._max_delta = e["max_delta_counter"]
        self._tx_counter: dict[int, int] = {}
        self._checkers: dict[int, e2e.Checker] = {}
        self._machines: dict[int, e2e.StateMachine] = {}
        self._latest: dict[str, Received] = {}
        self.sender_clock = SenderClock()
        self.rejected = 0
        self.backlogged = False  # a drain ended on its budget with frames still waiting (see drain)
        self._closed = False
        # authenticated commands (raess.secoc): the key is read when the first command is sent, the
        # freshness follows the firmware's published floor (AuthStatus)
        self._key = key
        self.freshness = secoc.FreshnessCounter()
        self._held: collections.deque[can.Message] = collections.deque()

    # ---- sending -------------------------------------------------------------------------------
    def _next_counter(self, frame_id: int) -> int:
        c = self._tx_counter.get(frame_id, -1)
        c = (c + 1) % e2e.COUNTER_MODULUS
        self._tx_counter[frame_id] = c
        return c

    def _build(self, name: str, values: Mapping[str, Any]) -> can.Message:
        msg_def = self.codec.message(name)
        counter = self._next_counter(msg_def.frame_id)
        data = self.codec.encode(name, values, counter)
        return can.Message(arbitration_id=msg_def.frame_id, data=data, is_extended_id=False, timestamp=time.time())

    def _transmit(self, msg: can.Message) -> None:
        self.bus.send(msg)
        self._record_sent(msg)

    def _record_sent(self, msg: can.Message) -> None:
        if self.session:
            msg.is_rx = False
            self.session.record_frame(msg)

    def send(self, name: str, signals: Mapping[str, Any] | None = None, **kw: Any) -> can.Message:
        msg = self._build(name, {**(signals or {}), **kw})
        self._transmit(msg)
        return msg

    def device_key(self) -> secoc.DeviceKey:
        """The key of ``security.key_file`` (relative to the checkout), read once."""
        if self._key is None:
            path = Path(self.cfg["security"]["key_file"])
            self._key = secoc.read_key(path if path.is_absolute() else repo_root() / path)
        return self._key

    def send_command(
        self, name: str, signals: Mapping[str, Any] | None = None, **kw: Any
    ) -> tuple[can.Message, can.Message]:
        """Send an authenticated command: the data frame, then at once its auth frame (ID + 1).

        The MAC covers the data frame's payload as sent (E2E CRC and counter included) and the full
        freshness value; both frames are built before either is sent, so they leave back to back.
        """
        msg_def = self.codec.message(name)
        if not is_authenticated(msg_def):
            raise ProtocolError(f"{name} is not an authenticated command")
        key = self.device_key().key
        if self.freshness.floor is None:
            self._learn_floor(timeout=0.3)
        data_msg = self._build(name, {**(signals or {}), **kw})
        fresh = self.freshness.next()
        auth = auth_message(msg_def, self.codec.db)
        auth_msg = self._build(
            auth.name,
            {
                "DataCounter": data_msg.data[1] & 0x0F,
                "FreshnessLow": fresh & 0xFFFF,
                "Mac": secoc.mac(key, msg_def.frame_id, bytes(data_msg.data), fresh),
            },
        )
        # both on the wire before either is recorded: the session log may sit on a slow filesystem (the
        # vcan VM's 9p share took > 100 ms: the firmware timed the pair out)
        self.bus.send(data_msg)
        self.bus.send(auth_msg)
        for m in (data_msg, auth_msg):
            self._record_sent(m)
        return data_msg, auth_msg

    def _learn_floor(self, timeout: float) -> None:
        """Read until the firmware's AuthStatus (10 Hz) tells its freshness floor; frames read meanwhile
        are kept, in order, for :meth:`poll`. Without one the own counter is used (a nack may follow)."""
        auth_id = self.codec.message("AuthStatus").frame_id
        deadline = time.monotonic() + timeout
        while self.freshness.floor is None and (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(left)
            if msg is None:
                break
            if msg.arbitration_id == auth_id:
                self.accept(msg)
            else:
                self._held.append(msg)

    # ---- receiving -----------------------------------------------------------------------------
    def poll(self, timeout: float = 0.0) -> Received | Rejected | None:
        """Read one frame (waiting up to ``timeout`` s); None when nothing arrived."""
        msg = self._held.popleft() if self._held else self.bus.recv(timeout)
        if msg is None:
            return None
        return self.accept(msg)

    def drain(self, budget_s: float) -> Iterator[Received | Rejected]:
        """The frames waiting, read for at most ``budget_s`` (the consumer's time between them included).

        A reader that takes the frames "until none is left" never returns when they arrive faster than it
        handles them -- a babbling node, or a host starved of CPU catching up. Measured: a procedure stuck
        in such a drain, reading the firmware's ~430 frames/s as they came, sent no heartbeat for 100 ms
        and the firmware stopped with HOST_LOST. What is left waits for the next call; the frames it holds
        grow old, and the freshness checks (sender's clock) turn that into a hold. A backlog is recorded
        when it begins and when it is gone."""
        end = self.clock() + budget_s
        while (r := self.poll(0.0)) is not None:
            yield r
            if self.clock() >= end:
                if not self.backlogged:
                    self.backlogged = True
                    if self.session:
                        why = f"reading stopped after its {budget_s * 1000:.1f} ms with frames still coming"
                        self.session.event("bus_backlog", text=why)
                return
        if self.backlogged:
            self.backlogged = False
            if self.session:
                self.session.event("bus_backlog_cleared", text="every waiting frame read")

    def accept(self, msg: can.Message) -> Received | Rejected:
        now = self.clock()
        if self.session:
            self.session.record_frame(msg)
        data = bytes(msg.data)
        try:
            msg_def = self.codec.message(msg.arbitration_id)
        except ProtocolError:
            return self._reject(msg, data, f"unknown ID {msg.arbitration_id:#x}")
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return self._reject(msg, data, f"{msg_def.name}: not a standard data frame")
        checker = self._checkers.setdefault(
            msg_def.frame_id, e2e.Checker(msg_def.frame_id, msg_def.length, self._max_delta)
        )
        machine = self._machines.setdefault(msg_def.frame_id, e2e.StateMachine(**self._sm_args))
        status = checker.check(data)
        state = machine.feed(status)
        if status is e2e.Status.ERROR:
            return self._reject(msg, data, f"{msg_def.name}: E2E error (CRC, counter or length)")
        _, signals = self.codec.decode(msg_def.frame_id, data)
        send_time: float | None
        up_sig = UPTIME_SIGNALS.get(msg_def.name)
        if up_sig is not None and status is e2e.Status.OK:
            self.sender_clock.observe(int(signals[up_sig]), now)
            send_time = int(signals[up_sig]) / 1000.0
        else:
            send_time = self.sender_clock.latest_uptime_s
        rec = Received(msg_def.name, msg_def.frame_id, signals, status, state, now, send_time)
        if status is e2e.Status.OK:
            self._latest[msg_def.name] = rec
            if msg_def.name == "AuthStatus" and self.node == "HOST":
                self.freshness.observe_floor(int(signals["FreshnessFloor"]))
        return rec

    def _reject(self, msg: can.Message, data: bytes, reason: str) -> Rejected:
        self.rejected += 1
        if self.session:
            self.session.event("frame_rejected", id=msg.arbitration_id, data=data.hex(), reason=reason)
        return Rejected(msg.arbitration_id, data, reason)

    def latest(self, name: str) -> Received | None:
        return self._latest.get(name)

    def state(self, name: str) -> e2e.ReceiverState:
        m = self._machines.get(self.codec.message(name).frame_id)
        return m.state if m else e2e.ReceiverState.NODATA

    def age(self, name: str, now: float | None = None) -> float:
        rec = self._latest.get(name)
        if rec is None:
            return float("inf")
        return self.sender_clock.age(rec.send_time_s, self.clock() if now is None else now)

    def is_fresh(self, name: str, now: float | None = None) -> bool:
        """Usable data: E2E state VALID and younger (in the sender's clock) than its timeout."""
        rec = self._latest.get(name)
        if rec is None or self.state(name) is not e2e.ReceiverState.VALID:
            return False
        return self.age(name, now) <= self.cfg.timeout_s(name)

    def close(self) -> None:
        """Shut the bus down; calling it again does nothing."""
        if not self._closed:
            self._closed = True
            try:
                self.bus.shutdown()
            except (can.CanError, OSError) as exc:  # the device vanished (a dead firmware's pty): nothing to close
                if self.session is not None:
                    self.session.event("bus_close_failed", error=str(exc))
