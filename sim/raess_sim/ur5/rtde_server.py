"""RTDE server (TCP 30004), protocol versions 1 and 2 (UR RTDE Guide).

Requests and replies: ``V`` protocol version (u16 -> u8 accepted), ``v`` controller version
(-> ``>IIII``), ``O`` output setup (v2: ``>d`` frequency + names -> u8 recipe id + types, ``NOT_FOUND`` per
unknown name, recipe then invalid), ``I`` input setup (names -> u8 recipe id + types; a field another
client owns is ``IN_USE`` and the recipe id 0), ``S`` start / ``P`` pause (-> u8 accepted), ``U`` data
package (client: u8 input recipe id + fields), ``M`` text message (accepted, logged). Output and input
recipe ids count from 1 per connection. Data packages go out at the recipe's frequency, at most the
controller's cycle rate (125 Hz CB3, 500 Hz e-Series).

Bad input never takes the server down: a size field below 3 or above :data:`rtde_wire.MAX_PACKET`
disconnects the client (the stream cannot be re-framed); malformed payloads are answered with a failure
reply (requests) or dropped (data, text); unknown packet types are ignored.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

from raess_sim.ur5 import rtde_wire as w
from raess_sim.ur5.controller import URController
from raess_sim.ur5.net import Client, TcpServer, recv_some
from raess_sim.ur5.rtde_variables import input_type, output_type

log = logging.getLogger(__name__)

RTDE_PORT = 30004

Getter = Callable[[dict[str, Any]], object]


def _getter(name: str) -> Getter:
    for prefix, key in (
        ("output_int_register_", "out_int"),
        ("output_double_register_", "out_double"),
        ("input_int_register_", "in_int"),
        ("input_double_register_", "in_double"),
    ):
        if name.startswith(prefix):
            i = int(name[len(prefix) :])
            return lambda s, k=key, i=i: s[k][i]
    for prefix, key in (("output_bit_register_", "out_bits"), ("input_bit_register_", "in_bits")):
        if name.startswith(prefix):
            i = int(name[len(prefix) :])
            return lambda s, k=key, i=i: bool((s[k] >> i) & 1)
    return lambda s, n=name: s[n]


class _OutputRecipe(w.Recipe):
    def __init__(self, recipe_id: int, names: list[str], types: list[str], divider: int) -> None:
        super().__init__(recipe_id, names, types)
        self.divider = divider
        self.getters = [_getter(n) for n in names]


class _Session:
    """One RTDE client connection."""

    def __init__(self, client: Client) -> None:
        self.client = client
        self.protocol = 1
        self.outputs: list[_OutputRecipe] = []
        self.invalid_output = False
        self.inputs: dict[int, w.Recipe] = {}
        self.owned: set[str] = set()
        self.started = False


class RTDEServer:
    """Serves one :class:`URController` on ``host:30004``."""

    def __init__(self, ctrl: URController, host: str, port: int = RTDE_PORT) -> None:
        self.ctrl = ctrl
        self.rate_hz = round(1.0 / ctrl.dt)
        self._server = TcpServer(host, port, self._handle, "rtde")
        self._sessions: list[_Session] = []
        self._owners: dict[str, _Session] = {}  # input field -> session that set it up
        self._lock = threading.Lock()
        self.text_messages: list[str] = []
        self._unplugged_until = 0.0

    def start(self) -> None:
        self._server.start()

    def stop(self) -> None:
        self._server.stop()

    # --- data out (called by the tick thread after every controller cycle) ---------------------------
    def drop_clients(self, seconds: float = 0.0) -> int:
        """Fault hook: every RTDE connection is cut (a pulled network cable) and, for ``seconds``, every new one
        closed at once (the cable still out); returns how many were cut."""
        if not (0.0 <= seconds <= 3600.0):  # as the tracker's cable (raess_sim.ndi.transport)
            raise ValueError(f"rtde_drop seconds must be in [0, 3600], got {seconds}")
        with self._lock:
            clients = [s.client for s in self._sessions]
            self._unplugged_until = time.monotonic() + seconds
        for c in clients:
            c.close()
        return len(clients)

    def has_subscribers(self) -> bool:
        with self._lock:
            return any(s.started and s.outputs for s in self._sessions)

    def publish(self, snap: dict[str, Any], tick: int) -> None:
        with self._lock:
            sessions = [s for s in self._sessions if s.started]
        for s in sessions:
            for r in s.outputs:
                if tick % r.divider == 0:
                    s.client.send(r.pack([g(snap) for g in r.getters]))

    # --- one client ------------------------------------------------------------------------------------
    def _handle(self, client: Client) -> None:
        if time.monotonic() < self._unplugged_until:
            client.close()
            return
        sess = _Session(client)
        with self._lock:
            self._sessions.append(sess)
        buf = b""
        try:
            while True:
                data = recv_some(client, lambda: self._server.stopping)
                if data is None:
                    return
                buf += data
                while len(buf) >= w.HEADER.size:
                    size, ptype = w.HEADER.unpack_from(buf)
                    if size < w.HEADER.size or size > w.MAX_PACKET:
                        log.info("rtde %s: bad packet size %d; disconnecting", client.peer, size)
                        return
                    if len(buf) < size:
                        break
                    payload, buf = buf[w.HEADER.size : size], buf[size:]
                    self._dispatch(sess, ptype, payload)
                    if client.closed.is_set():
                        return
        finally:
            with self._lock:
                self._sessions.remove(sess)
                for name in sess.owned:
                    if self._owners.get(name) is sess:
                        del self._owners[name]

    def _reply(self, sess: _Session, ptype: int, payload: bytes) -> None:
        sess.client.send(w.packet(ptype, payload))

    def _dispatch(self, sess: _Session, ptype: int, payload: bytes) -> None:
        if ptype == w.REQUEST_PROTOCOL_VERSION:
            ok = len(payload) == 2 and struct.unpack(">H", payload)[0] in (1, 2)
            if ok:
                sess.protocol = struct.unpack(">H", payload)[0]
            self._reply(sess, ptype, struct.pack(">B", int(ok)))
        elif ptype == w.GET_URCONTROL_VERSION:
            self._reply(sess, ptype, struct.pack(">IIII", *self.ctrl.version))
        elif ptype == w.CONTROL_PACKAGE_SETUP_OUTPUTS:
            self._setup_outputs(sess, payload)
        elif ptype == w.CONTROL_PACKAGE_SETUP_INPUTS:
            self._setup_inputs(sess, payload)
        elif ptype == w.CONTROL_PACKAGE_START:
            ok = not sess.invalid_output and bool(sess.outputs or sess.inputs)
            sess.started = ok
            self._reply(sess, ptype, struct.pack(">B", int(ok)))
        elif ptype == w.CONTROL_PACKAGE_PAUSE:
            sess.started = False
            self._reply(sess, ptype, b"\x01")  # "the controller will always accept a pause command"
        elif ptype == w.DATA_PACKAGE:
            self._data(sess, payload)
        elif ptype == w.TEXT_MESSAGE:
            self.text_messages.append(payload.decode("utf-8", errors="replace"))
        else:
            log.info("rtde %s: unknown packet type %d ignored", sess.client.peer, ptype)

    def _setup_outputs(self, sess: _Session, payload: bytes) -> None:
        version = self.ctrl.version[:2]
        if sess.protocol >= 2:
            if len(payload) < 8:
                self._reply(sess, w.CONTROL_PACKAGE_SETUP_OUTPUTS, b"\x00")
                return
            (freq,) = struct.unpack_from(">d", payload)
            names = w.split_names(payload[8:])
        else:
            freq, names = float(self.rate_hz), w.split_names(payload)
        types = [output_type(n, version) for n in names]
        valid = bool(names) and "NOT_FOUND" not in types and 1.0 <= freq <= self.rate_hz
        rid = len(sess.outputs) + 1 if valid else 0
        if valid and rid <= 255:
            divider = max(1, round(self.rate_hz / freq))
            sess.outputs.append(_OutputRecipe(rid, names, types, divider))
        else:
            rid = 0
            sess.invalid_output = True
        self._reply(sess, w.CONTROL_PACKAGE_SETUP_OUTPUTS, struct.pack(">B", rid) + ",".join(types).encode())

    def _setup_inputs(self, sess: _Session, payload: bytes) -> None:
        version = self.ctrl.version[:2]
        names = w.split_names(payload)
        with self._lock:
            types = []
            for n in names:
                t = input_type(n, version)
                owner = self._owners.get(n)
                if t != "NOT_FOUND" and owner is not None and owner is not sess:
                    t = "IN_USE"
                types.append(t)
            valid = bool(names) and not any(t in ("NOT_FOUND", "IN_USE") for t in types)
            rid = len(sess.inputs) + 1 if valid else 0
            if valid and rid <= 255:
                sess.inputs[rid] = w.Recipe(rid, names, types)
                for n in names:
                    self._owners[n] = sess
                    sess.owned.add(n)
            else:
                rid = 0
        self._reply(sess, w.CONTROL_PACKAGE_SETUP_INPUTS, struct.pack(">B", rid) + ",".join(types).encode())

    def _data(self, sess: _Session, payload: bytes) -> None:
        if not payload:
            return
        recipe = sess.inputs.get(payload[0])
        if recipe is None or not sess.started:
            return
        try:
            values = recipe.unpack(payload)
        except struct.error:
            log.info("rtde %s: data package of the wrong size for recipe %d dropped", sess.client.peer, payload[0])
            return
        self.ctrl.write_inputs(values)
