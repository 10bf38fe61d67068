"""The fault catalogue on the simulated OR (HIL suite): faults that the mode tests do not inject,
each with its expected safe reaction, checked and timed on the world's own record, and written to the
catalogue report (hil_tests/fault_report.py). The OR is the mode tests' (hil_tests/operating_room.py); the
destructive faults (robot protective stop, firmware killed) come last.

Link faults are written into the firmware's serial link (the pty) beside the host, as a noisy or hostile
line would: garbage, bit flips, dropped bytes, a replayed command pair from the session's own bus log, and
a forged command with a valid E2E protection but no key.

Random fault schedules (hypothesis; ``RAESS_FAULT_SCHEDULES`` examples, 3 by default) then check the
safety invariants on the same record: no stop clears by itself, the slow zone holds V_S, every stop
brings the robot to rest within its deceleration time, and the session's bus log holds every frame.
"""

from __future__ import annotations

import json
import os
import random
import signal
import time
from collections.abc import Iterator

import can
import numpy as np
import pytest
from fault_report import Catalogue
from hypothesis import given, settings
from hypothesis import strategies as st
from raess.codec import Codec
from raess.console.link import send_command
from raess.replay import decode_log
from raess.scenarios.operating_room import MOVING_MM_S, OperatingRoom, operating_room
from raess.scenarios.world_record import (
    AT_REST_MM_S,
    SLOW_TOLERANCE,
    WorldRecord,
    permit_drop_after,
    rest_after_robot_t,
)

ROBOT_HOST = "127.0.0.74"
HOVER_DEPTH_MM = 30.0  # in front of the nostril, where the scope touches nothing
HOVER_SPAN_MM = 1.0  # "hovering": the TCP stayed within this of where it was, over 0.5 s
JUMP_FOLLOWED_MM = 2.5  # an outlier chased for 0.3 s moves the TCP ~6 mm (V_0 = 20 mm/s); hovering ~1 mm


@pytest.fixture(scope="module")
def orr(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OperatingRoom]:
    with operating_room(tmp_path_factory.mktemp("faults"), ROBOT_HOST) as room:
        yield room


def hover(orr: OperatingRoom) -> None:
    """No stop, the instrument held still 30 mm in front of the nostril (free space, tremor only), left pedal
    held, settled: the robot hovers."""
    orr.ctl.call("pedal", which="left", pressed=False)
    orr.clear_stops()
    scene = json.loads((orr.run_dir / "scene_truth.json").read_text())
    point = np.asarray(scene["nostril_mm"]) - HOVER_DEPTH_MM * np.asarray(scene["nasal_axis"])
    orr.ctl.call("point", mm=point.tolist(), seconds=0.6)
    time.sleep(0.9)
    orr.ctl.call("pedal", which="left", pressed=True)
    deadline = time.monotonic() + 8.0  # the scope closes in on its target, then hovers (tremor and tracker
    while time.monotonic() < deadline:  # noise now and then cross eps_DL: sub-millimetre corrections)
        time.sleep(0.5)
        t = orr.world_t()
        if _span(tcp_mm(orr.record(), t - 0.5, t)) < HOVER_SPAN_MM:
            return
    raise AssertionError("the robot did not settle to hover in front of the nostril")


def _span(p: np.ndarray) -> float:
    return float(np.linalg.norm(p - p[0], axis=1).max()) if len(p) else float("inf")


def tcp_mm(rec: WorldRecord, world_t0: float, world_t1: float) -> np.ndarray:
    """TCP positions (mm, base frame) of the controller cycles between two world times."""
    m = rec.window(world_t0, world_t1)
    return np.array([rec.kin.fk(q)[:3] for q in rec.q[m]]) * 1000.0


def pty_of(orr: OperatingRoom) -> str:
    spec = json.loads((orr.run_dir / "endpoints.json").read_text())["firmware"]["bus"]
    return spec.removeprefix("slcan:").split("?")[0]


def inject(orr: OperatingRoom, data: bytes) -> None:
    """Bytes onto the firmware's serial link, beside the host's own (write only: the host keeps reading)."""
    fd = os.open(pty_of(orr), os.O_WRONLY | os.O_NOCTTY)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)


def slcan(frame_id: int, data: bytes) -> bytes:
    return f"t{frame_id:03X}{len(data)}{data.hex().upper()}\r".encode()


def frames(orr: OperatingRoom, after_wall: float) -> list[tuple[can.Message, str, dict | str]]:
    return [f for f in decode_log(orr.session / "bus.log") if f[0].timestamp >= after_wall]


def latest(orr: OperatingRoom, name: str, after_wall: float = 0.0) -> dict:
    got = [s for m, n, s in frames(orr, after_wall) if n == name and isinstance(s, dict) and m.is_rx]
    assert got, f"no {name} from the firmware in the bus log"
    return got[-1]


def host_pair(orr: OperatingRoom, data_name: str) -> tuple[can.Message, can.Message]:
    """The last authenticated command the host sent: its data frame and auth frame, as on the wire."""
    sent = [(m, n) for m, n, _ in frames(orr, 0.0) if not m.is_rx]
    for i in range(len(sent) - 1, 0, -1):
        if sent[i - 1][1] == data_name and sent[i][0].arbitration_id == sent[i - 1][0].arbitration_id + 1:
            return sent[i - 1][0], sent[i][0]
    raise AssertionError(f"the host never sent {data_name} with its auth frame")


@pytest.mark.timeout(60, func_only=True)
def test_tracker_outlier_jump_is_not_followed(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """A 40 mm jump of the instrument marker for 0.3 s (a reflection, above eps_DH = 30 mm): the dead zone holds
    the tracked point (paper 1 Sec. III.B); the scope does not chase it."""
    hover(orr)
    t0 = orr.world_t()
    orr.ctl.call("jump", tool="instrument", mm=[0.0, 40.0, 0.0], seconds=0.3)
    time.sleep(1.2)
    rec = orr.record()
    moved = _span(tcp_mm(rec, t0, t0 + 1.0))
    permit_drops = [e for e in rec.events("permit", after=t0) if e["value"] is False]
    ok = moved < JUMP_FOLLOWED_MM and not permit_drops
    catalogue.add("tracker outlier jump (40 mm, 0.3 s)", "not followed (dead zone eps_DH); no stop", None, None, ok,
                  f"TCP moved {moved:.2f} mm")  # fmt: skip
    assert moved < JUMP_FOLLOWED_MM, f"the scope followed the outlier: TCP moved {moved:.2f} mm"
    assert not permit_drops, f"an outlier stopped the robot: {permit_drops}"


def _heartbeat_line(orr: OperatingRoom) -> can.Message:
    return next(m for m, n, _ in reversed(frames(orr, 0.0)) if not m.is_rx and n == "HostHeartbeat")


def _corrupted(msg: can.Message, byte: int, mask: int) -> bytes:
    data = bytearray(msg.data)
    data[byte] ^= mask
    return slcan(msg.arbitration_id, bytes(data))


@pytest.mark.timeout(60, func_only=True)
def test_link_garbage_a_bit_flip_and_dropped_bytes_are_rejected_without_effect(
    orr: OperatingRoom, catalogue: Catalogue
) -> None:
    """Noise on the serial link: random bytes, one heartbeat with a flipped bit, a line with bytes dropped.
    The firmware rejects and counts them (FwStatus.RejectedFrames) and acts on none; one E2E error is within
    the receiver state machine's budget (``e2e.max_error_valid``), so the permit stays up and the robot hovers."""
    hover(orr)
    wall0 = time.time()
    before = int(latest(orr, "FwStatus")["RejectedFrames"])
    hb = _heartbeat_line(orr)
    line = slcan(hb.arbitration_id, bytes(hb.data))
    rng = random.Random(7)
    garbage = bytes(b for b in (rng.randrange(256) for _ in range(400)) if b not in b"\r\n\x07tT")[:200]
    t0 = orr.world_t()
    inject(orr, garbage + b"\r")  # garbage, then a line end
    inject(orr, _corrupted(hb, 3, 0x10))  # bit flip: the E2E CRC catches it
    inject(orr, line[:5] + line[8:])  # dropped bytes: a short line
    time.sleep(1.0)
    rec = orr.record()
    after = int(latest(orr, "FwStatus", wall0 + 0.5)["RejectedFrames"])
    rejected = (after - before) % 256
    drops = [e for e in rec.events("permit", after=t0) if e["value"] is False]
    ok = rejected >= 2 and not drops
    catalogue.add("serial garbage, one bit flip, dropped bytes", "rejected and counted; no effect", None, None, ok,
                  f"{rejected} frames rejected")  # fmt: skip
    assert rejected >= 2, f"the firmware counted {rejected} rejected frames"
    assert not drops, f"line noise within the E2E budget dropped the permit: {drops}"


@pytest.mark.timeout(60, func_only=True)
def test_a_burst_of_corrupted_heartbeats_fails_safe(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """Two corrupted heartbeats within the E2E window (more than ``e2e.max_error_valid``): the receiver state
    machine declares the heartbeat channel INVALID, its frames are no longer used until it recovers, and the
    host watchdog stops the robot (HOST_LOST) within ``firmware.host_timeout_ms`` -- a link this noisy is not
    trusted with the dead-man. Latched; the operator clears it."""
    hover(orr)
    hb = _heartbeat_line(orr)
    t0 = orr.world_t()
    inject(orr, _corrupted(hb, 3, 0x10) + _corrupted(hb, 0, 0xFF))
    time.sleep(1.0)
    rec = orr.record()
    bound = orr.cfg["firmware"]["host_timeout_ms"] / 1000.0 + orr.allow.margin_s
    drop = permit_drop_after(rec, t0)
    reason = orr.firmware_reason()
    ok = drop <= bound and reason == "HOST_LOST"
    catalogue.add("burst of corrupted heartbeats (2 in the E2E window)", "E2E INVALID -> HOST_LOST stop (latched)",
                  drop, bound, ok, reason)  # fmt: skip
    assert drop <= bound, f"permit dropped {drop * 1000:.0f} ms after the burst (bound {bound * 1000:.0f})"
    assert reason == "HOST_LOST", reason


@pytest.mark.timeout(90, func_only=True)
def test_replayed_and_forged_stop_clears_are_refused(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """While a force stop is latched: the host's last stop-clear, replayed byte for byte from the bus log, and
    a forged one (valid E2E, made-up MAC) are refused and counted (AuthStatus.AuthRejects); the stop holds.
    The operator's own clear still works afterwards."""
    hover(orr)
    al = orr.allow
    data_msg, auth_msg = host_pair(orr, "StopClearReq")  # the clear of the last stop (hover() made one)
    orr.ctl.call("force", newtons=[0.0, 0.0, 1.5 * al.eps_high_n])
    time.sleep(0.5)
    orr.ctl.call("force", newtons=None)
    time.sleep(0.3)
    wall0 = time.time()
    rejects0 = int(latest(orr, "AuthStatus")["AuthRejects"])
    t0 = orr.world_t()
    inject(orr, slcan(data_msg.arbitration_id, bytes(data_msg.data)) + slcan(auth_msg.arbitration_id,
                                                                            bytes(auth_msg.data)))  # fmt: skip
    time.sleep(0.4)
    codec = Codec()
    _, clear = codec.decode(data_msg.arbitration_id, bytes(data_msg.data), choices=False)
    _, auth = codec.decode(auth_msg.arbitration_id, bytes(auth_msg.data), choices=False)
    counter = (int(clear["E2E_Counter"]) + 1) % 15
    fresh = int(latest(orr, "AuthStatus")["FreshnessFloor"]) + 1
    forged_data = codec.encode("StopClearReq", {k: v for k, v in clear.items() if not k.startswith("E2E")}, counter)
    forged_auth = codec.encode("StopClearAuth", {"DataCounter": counter, "FreshnessLow": fresh & 0xFFFF,
                                                 "Mac": (int(auth["Mac"]) ^ 0x5A5A5A5A) & 0xFFFFFFFF},
                               (int(auth["E2E_Counter"]) + 1) % 15)  # fmt: skip
    inject(orr, slcan(0x30, forged_data) + slcan(0x31, forged_auth))
    time.sleep(1.0)
    rec = orr.record()
    rejects = int(latest(orr, "AuthStatus", wall0)["AuthRejects"]) - rejects0
    acks = [s for m, n, s in frames(orr, wall0) if n == "CmdAck" and isinstance(s, dict)]
    ok_acks = [a for a in acks if a.get("Result") == "OK"]
    ups = [e for e in rec.events("permit", after=t0) if e["value"] is True]
    ok = not ok_acks and not ups and rejects >= 1
    catalogue.add("replayed and forged stop-clear (while stopped)", "refused, counted; the stop holds", None, None,
                  ok, f"AuthRejects +{rejects}, acks {[a.get('Result') for a in acks]}")  # fmt: skip
    assert not ups, "a replayed or forged command cleared the stop"
    assert not ok_acks, f"the firmware accepted a forged or replayed command: {acks}"
    assert rejects >= 1, f"AuthRejects +{rejects}: the forged MAC was not counted ({acks})"
    orr.clear_stops()  # the operator's own clear, with the key, still works


@pytest.mark.timeout(30, func_only=True)
def test_out_of_range_configuration_is_refused_with_its_range(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """A threshold outside the catalogue's range, from the console: refused with the range named, nothing sent
    and nothing changed (the firmware's own OUT_OF_RANGE nack is tested on the link: test_loopback)."""
    wall0 = time.time()
    reply = send_command(orr.operator, "set_param", name="PEDAL_DEBOUNCE_MS", value=5000)
    time.sleep(0.3)
    sent = [n for m, n, _ in frames(orr, wall0) if not m.is_rx and n == "ConfigCmd"]
    ok = not reply["ok"] and "outside" in reply["reply"] and not sent
    catalogue.add("out-of-range configuration (console)", "refused with the range; nothing sent", None, None, ok,
                  reply["reply"])  # fmt: skip
    assert not reply["ok"] and "outside" in reply["reply"], reply
    assert not sent, "an out-of-range value went onto the bus"


# ---- random fault schedules (hypothesis) with invariants on the world's record -------------------------------
FAULTS = st.sampled_from(["force_slow", "force_high", "occlude", "pedal_release", "jump"])
SCHEDULE = st.lists(st.tuples(st.floats(0.3, 4.0), FAULTS, st.floats(0.2, 1.2)), min_size=1, max_size=4)


def _apply(orr: OperatingRoom, kind: str, seconds: float) -> None:
    al = orr.allow
    if kind == "force_slow":
        orr.ctl.call("force", newtons=[0.0, 0.0, (al.eps_low_n + al.eps_high_n) / 2])
    elif kind == "force_high":
        orr.ctl.call("force", newtons=[0.0, 0.0, 1.5 * al.eps_high_n])
    elif kind == "occlude":
        orr.ctl.call("occlude", tool="instrument", seconds=seconds)
    elif kind == "pedal_release":
        orr.ctl.call("pedal", which="left", pressed=False)
    elif kind == "jump":
        orr.ctl.call("jump", tool="instrument", mm=[0.0, 0.0, 45.0], seconds=seconds)


def _undo(orr: OperatingRoom, kind: str) -> None:
    if kind in ("force_slow", "force_high"):
        orr.ctl.call("force", newtons=None)
    elif kind == "pedal_release":
        orr.ctl.call("pedal", which="left", pressed=True)


@pytest.mark.timeout(240, func_only=True)
@settings(max_examples=int(os.environ.get("RAESS_FAULT_SCHEDULES", "3")), deadline=None, database=None)
@given(schedule=SCHEDULE)
def test_random_fault_schedules_keep_the_invariants(orr: OperatingRoom, schedule: list) -> None:
    """Any schedule of faults while following: (1) no stop clears by itself -- the permit comes back only after
    an operator clear; (2) within the slow-zone allowance of a force in eps_L..eps_H the TCP is at or below V_S;
    (3) after every permit drop the robot is at rest within the safeguard stop's deceleration time; (4) every
    line of the session's bus log is a frame (nothing torn but possibly the last)."""
    orr.start_following()
    time.sleep(1.0)
    events: list[tuple[float, str, float]] = []  # (monotonic start, kind, duration)
    t_start = time.monotonic()
    pending: list[tuple[float, str]] = []
    for at, kind, seconds in sorted(schedule):
        while pending and pending[0][0] <= t_start + at:
            _undo(orr, pending.pop(0)[1])
        time.sleep(max(0.0, t_start + at - time.monotonic()))
        events.append((time.monotonic(), kind, seconds))
        _apply(orr, kind, seconds)
        pending = sorted([*pending, (time.monotonic() + seconds, kind)])
    for t_end, kind in pending:
        time.sleep(max(0.0, t_end - time.monotonic()))
        _undo(orr, kind)
    time.sleep(1.5)
    rec = orr.record()
    al = orr.allow
    host_events = [json.loads(x) for x in (orr.session / "events.jsonl").read_text().splitlines() if x.strip()]
    clears = [
        float(e["mono"]) for e in host_events if e.get("kind") == "operator" and "clear_stop" in e.get("text", "")
    ]
    t_begin = events[0][0] - 1.0
    # (1) the permit rises only within 1 s after an operator clear
    for e in rec.world_events:
        if e.get("kind") == "permit" and e["value"] is True and float(e.get("mono", 0)) > t_begin:
            assert any(0 <= float(e["mono"]) - c <= 1.0 for c in clears), f"the permit came back by itself: {e}"
    # (2) slow zone, while the force was on and nothing else stopped the robot
    for t0, kind, seconds in events:
        if kind == "force_slow" and seconds > al.slow_s + 0.1:
            w0, w1 = rec.world_time(t0 + al.slow_s), rec.world_time(t0 + seconds - 0.05)
            v = rec.max_speed(w0, w1)
            assert v <= al.v_slow_mm_s * SLOW_TOLERANCE + 1e-9, f"{v:.2f} mm/s in the slow zone ({schedule})"
    # (3) after each permit drop: at rest within the safeguard deceleration, while the permit stays low
    drops = [e for e in rec.events("permit") if e["value"] is False and float(e.get("mono", 0)) > t_begin]
    for d in drops:
        ups = [e["t"] for e in rec.events("permit", after=d["t"]) if e["value"] is True]
        end = min([*ups, d["t"] + 1.5])
        settle = rec.safeguard_stop_time() + 3 * al.cycle_s
        if end - d["t"] > settle + 0.1:
            v = rec.max_speed(d["t"] + settle, end)
            assert v < AT_REST_MM_S, f"TCP at {v:.2f} mm/s {settle * 1000:.0f} ms after a permit drop ({schedule})"
    # (4) the bus log: every line a frame
    lines = (orr.session / "bus.log").read_text().splitlines()
    frames_read = sum(1 for _ in can.LogReader(str(orr.session / "bus.log")))
    assert frames_read >= len(lines) - 1, f"{len(lines) - frames_read} torn lines in the bus log"


@pytest.mark.timeout(60, func_only=True)
def test_robot_protective_stop_stops_and_is_never_cleared_by_itself(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """The UR5's own protective stop while following: the robot is at rest within the stop's deceleration,
    timed from the stop on the controller's own clock, the host goes to STOPPED with the robot's reason, and
    the stop is still there 2 s later."""
    orr.start_following()
    time.sleep(3.5)
    t0 = orr.world_t()
    moving = orr.record().max_speed(t0 - 1.0, t0)
    assert moving > MOVING_MM_S, f"the robot was not following before the protective stop ({moving:.2f} mm/s)"
    orr.ctl.call("protective_stop")
    time.sleep(2.5)
    rec = orr.record()
    bound = rec.safeguard_stop_time() + 3 * orr.allow.cycle_s  # protective decelerates faster than safeguard
    stops = [t for t in rec.robot_event_times("protective_stop") if t >= rec.robot_time(t0)]
    assert stops, "the controller recorded no protective stop"
    rest = rest_after_robot_t(rec, stops[0], stops[0] + 2.4)
    bits = orr.ctl.call("status")["safety_status_bits"]
    stopped = [json.loads(x) for x in (orr.session / "commands.jsonl").read_text().splitlines()
               if '"STOPPED"' in x and "protective" in x]  # fmt: skip
    ok = rest <= bound and bits & (1 << 2) and stopped
    catalogue.add("robot protective stop", "robot at rest; host STOPPED; no self-clear", rest, bound, bool(ok))
    assert rest <= bound, f"TCP not at rest {rest * 1000:.0f} ms after the protective stop (bound {bound * 1000:.0f})"
    assert bits & (1 << 2), f"the protective stop cleared itself: safety bits {bits:#x}"
    assert stopped, "the host did not go to STOPPED on the robot's protective stop"


@pytest.mark.timeout(60, func_only=True)
def test_firmware_killed_drops_the_permit_within_the_sim_io_timeout(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """The firmware process dies (SIGKILL): its outputs go stale, and the world's fail-safe permit input drops
    within ``sim_io.permit_timeout_ms`` (+ one output refresh) -- the robot's safeguard stop follows. The
    host sees the firmware stale and stops."""
    pid = int(json.loads((orr.run_dir / "endpoints.json").read_text())["firmware"]["pid"])
    deadline = time.monotonic() + 10.0
    while not orr.ctl.call("status")["permit"] and time.monotonic() < deadline:  # the firmware's own stop, if any
        send_command(orr.operator, "clear_stop", reason=orr.firmware_reason())
        time.sleep(0.3)
    assert orr.ctl.call("status")["permit"], "the permit must be up before the firmware is killed"
    t0 = orr.world_t()
    os.kill(pid, signal.SIGKILL)
    time.sleep(1.5)
    rec = orr.record()
    cfg = orr.cfg["sim_io"]
    bound = (cfg["permit_timeout_ms"] + cfg["output_refresh_ms"]) / 1000.0 + 0.005  # + the world's 1 ms ticks
    drop = permit_drop_after(rec, t0)
    catalogue.add("firmware killed", "run permit low (sim-I/O stale); robot safeguard stop", drop, bound,
                  drop <= bound)  # fmt: skip
    assert drop <= bound, f"permit dropped {drop * 1000:.0f} ms after the firmware died (bound {bound * 1000:.0f})"
