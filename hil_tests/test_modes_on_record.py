"""Mode logic on the simulated robot's own record (paper 1 Fig. 6 and Fig. 10).

One simulated OR for the module: the world (UR5 over RTDE, NDI tracker, pedals, tissue, IMU), the native
firmware, and the host in its own process (``raess.host_process --no-hyperboloid``: the real host -- clears
the power-on stop, registers, fits the nostril, then runs the control loop with its operator socket -- set
up as for paper 1's Fig. 10 tracking experiment, without the hyperboloid, so that the mode logic is what
limits the robot). The test plays the surgeon through the world's control socket (pedals, hand motion,
tissue force, marker occlusion) and the operator through the host's operator socket (stop, clear), and
judges only the world's record (``robot/ur5_truth.csv``, ``robot/ur5_events.jsonl``, ``world.csv``,
``world_events.jsonl``), never what the host believes.

Each test restarts the world's ``wander`` hand (a fixed seed: the same motion every run) with the left
pedal held, so the timings below fall on the same parts of the hand's path every time. The allowances
are built from ``config/raess.toml`` (:class:`world_record.Allowances`).
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator

import pytest
from fault_report import Catalogue
from raess.console.link import send_command
from raess.scenarios.operating_room import MOVING_MM_S, OperatingRoom, operating_room
from raess.scenarios.world_record import AT_REST_MM_S, SAFEGUARD_BIT, SLOW_TOLERANCE, permit_drop_after, rest_after

ROBOT_HOST = "127.0.0.70"


@pytest.fixture(scope="module")
def orr(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OperatingRoom]:
    with operating_room(tmp_path_factory.mktemp("modes"), ROBOT_HOST) as room:
        yield room


@pytest.mark.timeout(40, func_only=True)
def test_left_pedal_released_while_following_the_tcp_comes_to_rest(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """Paper 1 Fig. 10: the left pedal is a dead-man; released, the robot hovers (at rest) within the allowance."""
    orr.start_following()
    time.sleep(3.6)  # the hand moves at ~16 mm/s from 3 s on
    orr.ctl.call("pedal", which="left", pressed=False)
    time.sleep(1.8)
    rec = orr.record()
    release = orr.last(rec, "pedal", which="left", pressed=False)
    assert rec.max_speed(release - 1.0, release) > MOVING_MM_S, "the robot was not following before the release"
    rest = rec.max_speed(release + orr.allow.pedal_s, release + 1.6)
    catalogue.add("left pedal released while following", "hold: TCP at rest", rest_after(rec, release, release + 1.6),
                  orr.allow.pedal_s, rest < AT_REST_MM_S)  # fmt: skip
    assert rest < AT_REST_MM_S, (
        f"TCP at {rest:.2f} mm/s between {orr.allow.pedal_s * 1000:.0f} ms and 1.6 s after the pedal was released"
    )


@pytest.mark.timeout(40, func_only=True)
def test_tracker_loss_holds_and_following_resumes_only_when_visible_with_the_pedal_held(
    orr: OperatingRoom, catalogue: Catalogue
) -> None:
    """Instrument marker hidden -> hold (at rest); visible again with the pedal held -> follows again; visible
    again with the pedal released -> stays at rest until the pedal is held."""
    orr.start_following()
    time.sleep(3.3)
    orr.ctl.call("occlude", tool="instrument", seconds=1.2)  # while the hand moves fast
    time.sleep(1.2 + 1.5)
    orr.ctl.call("occlude", tool="instrument", seconds=1.0)
    time.sleep(0.3)
    orr.ctl.call("pedal", which="left", pressed=False)  # released while hidden
    time.sleep(0.7 + 0.8)  # visible again for 0.8 s, pedal up
    orr.ctl.call("pedal", which="left", pressed=True)
    time.sleep(1.6)
    rec = orr.record()
    hidden1, hidden2 = (float(e["t"]) for e in rec.events("occlude")[-2:])
    press2 = orr.last(rec, "pedal", which="left", pressed=True)
    a = orr.allow.tracker_s
    assert rec.max_speed(hidden1 - 1.0, hidden1) > MOVING_MM_S, "the robot was not following before the occlusion"
    v = rec.max_speed(hidden1 + a, hidden1 + 1.2)
    catalogue.add("tracker occlusion (instrument marker, 1.2 s)", "hold: TCP at rest; resumes when visible",
                  rest_after(rec, hidden1, hidden1 + 1.2), a, v < AT_REST_MM_S)  # fmt: skip
    assert v < AT_REST_MM_S, f"TCP at {v:.2f} mm/s while the instrument was hidden (from {a * 1000:.0f} ms)"
    v = rec.max_speed(hidden1 + 1.2, hidden1 + 2.7)
    assert v > MOVING_MM_S, f"following did not resume when the instrument was visible again ({v:.2f} mm/s)"
    v = rec.max_speed(hidden2 + a, press2)
    assert v < AT_REST_MM_S, f"TCP at {v:.2f} mm/s: it moved with the instrument visible but the pedal up"
    v = rec.max_speed(press2, press2 + 1.5)
    assert v > MOVING_MM_S, f"following did not resume when the pedal was held again ({v:.2f} mm/s)"


@pytest.mark.timeout(40, func_only=True)
def test_force_in_the_slow_zone_limits_the_tcp_to_v_s(orr: OperatingRoom, catalogue: Catalogue) -> None:
    """Paper 1 Algorithm 1: eps_L <= f < eps_H -> v = V_S (tissue profile); the robot still follows, slowly."""
    al = orr.allow
    orr.start_following()
    time.sleep(3.5)  # the hand moves at ~16 mm/s
    orr.ctl.call("force", newtons=[0.0, 0.0, (al.eps_low_n + al.eps_high_n) / 2])
    time.sleep(2.2)
    orr.ctl.call("force", newtons=None)
    time.sleep(0.2)
    rec = orr.record()
    on = next(e["t"] for e in reversed(rec.events("extra_force")) if e["newtons"] is not None)
    # the window ends where the world took the force away, by its own clock: the world's time slips behind the
    # wall clock when its loop is starved (CI: 2.0 s of world time were 2.26 s of the robot's, past the
    # removal, and the robot following at 6 mm/s after it was judged as if in the slow zone)
    off = min(e["t"] for e in rec.events("extra_force", after=on) if e["newtons"] is None)
    end = min(on + 2.0, off - al.cycle_s)
    assert rec.max_speed(on - 0.5, on) > 2 * al.v_slow_mm_s, "the robot was not following faster than V_S before"
    v = rec.max_speed(on + al.slow_s, end)
    catalogue.add("force in the slow zone (eps_L..eps_H)", f"TCP at or below V_S = {al.v_slow_mm_s} mm/s",
                  rest_after(rec, on, end, al.v_slow_mm_s * SLOW_TOLERANCE), al.slow_s,
                  v <= al.v_slow_mm_s * SLOW_TOLERANCE)  # fmt: skip
    assert v <= al.v_slow_mm_s * SLOW_TOLERANCE, (
        f"TCP at {v:.2f} mm/s in the slow zone (V_S = {al.v_slow_mm_s} mm/s, from {al.slow_s * 1000:.0f} ms)"
    )
    assert v > 0.5 * al.v_slow_mm_s, f"the robot stopped instead of following at V_S ({v:.2f} mm/s)"


@pytest.mark.timeout(40, func_only=True)
@pytest.mark.parametrize("cause", ["force_high", "stop_request"])
def test_firmware_stop_safeguard_stops_the_ur5_and_it_stays_stopped(
    orr: OperatingRoom, cause: str, catalogue: Catalogue
) -> None:
    """Force >= eps_H, or an operator StopRequest: the firmware drops its run permit, the UR5 safeguard-stops
    through it, and nothing clears the stop by itself (docs/architecture.md: no layer clears a stop) -- not
    when the force is gone, not with the pedal still held and the host running."""
    al = orr.allow
    orr.start_following()
    time.sleep(3.5)
    t_cmd = orr.world_t()
    if cause == "force_high":
        orr.ctl.call("force", newtons=[0.0, 0.0, 1.5 * al.eps_high_n])
        t_cmd = orr.last(orr.record(), "extra_force")  # the world's own time of the force step
        bound = al.permit_s
    else:
        assert send_command(orr.operator, "stop")["ok"]
        bound = al.permit_s + al.margin_s  # through the host's operator socket and loop first
    time.sleep(1.0)
    orr.ctl.call("force", newtons=None)  # the cause is gone ...
    time.sleep(2.0)  # ... the pedal is still held and the host runs: the stop must hold
    t_end = orr.world_t()
    rec = orr.record()
    off = [e for e in rec.events("permit", after=t_cmd) if e["value"] is False]
    what = {"force_high": "force spike >= eps_H", "stop_request": "operator stop (console)"}[cause]
    catalogue.add(f"{what}: run permit", "firmware stop, run permit low (latched)", permit_drop_after(rec, t_cmd),
                  bound, bool(off) and off[0]["t"] - t_cmd <= bound)  # fmt: skip
    catalogue.add(f"{what}: robot", "UR5 safeguard stop, TCP at rest, never released by itself",
                  rest_after(rec, t_cmd, t_end), bound + rec.safeguard_stop_time() + 2 * al.cycle_s,
                  rest_after(rec, t_cmd, t_end) <= bound + rec.safeguard_stop_time() + 2 * al.cycle_s)  # fmt: skip
    assert off, "the world never saw the run permit drop"
    assert off[0]["t"] - t_cmd <= bound, f"permit dropped {(off[0]['t'] - t_cmd) * 1000:.0f} ms after the {cause}"
    assert not [e for e in rec.events("permit", after=off[0]["t"]) if e["value"] is True and e["t"] <= t_end], (
        "the permit came back by itself"
    )
    # the world samples the controller's clock at 200 Hz: allow one record period and a controller cycle
    r_cmd, r_end = rec.robot_time(t_cmd) - 0.005 - al.cycle_s, rec.robot_time(t_end)
    stops = [e for e in rec.robot_events if e["event"] == "safeguard_stop" and e["t"] >= r_cmd]
    assert stops and stops[0]["detail"] == "permit low", f"no safeguard stop through the permit: {rec.robot_events}"
    r_stop = float(stops[0]["t"])
    released = [t for t in rec.robot_event_times("safeguard_released") if r_stop < t <= r_end]
    assert not released, f"the UR5's safeguard stop was released at controller time {released}"
    after = (rec.robot_t >= r_stop + 2 * al.cycle_s) & (rec.robot_t <= r_end)
    assert after.any() and all(rec.safety_bits[after] & SAFEGUARD_BIT), "safeguard bit not held until the end"
    at_rest = (rec.robot_t >= r_stop + rec.safeguard_stop_time() + 2 * al.cycle_s) & (rec.robot_t <= r_end)
    v = float(rec.speed_mm_s(at_rest).max())
    assert v < AT_REST_MM_S, f"TCP at {v:.2f} mm/s during the safeguard stop"


def _freeze(pids: list[int], seconds: float, stagger_s: float = 0.003) -> None:
    """SIGSTOP the processes, then SIGCONT them in the order given, ``stagger_s`` apart."""
    for pid in pids:
        os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        for pid in pids:
            os.kill(pid, signal.SIGCONT)
            time.sleep(stagger_s)


@pytest.mark.timeout(60, func_only=True)
def test_a_machine_stall_drops_no_permit_a_stalled_firmware_does(orr: OperatingRoom) -> None:
    """The firmware's outputs are judged on the world's clock: world and firmware frozen together for 60 ms
    (a machine stall: nothing moved meanwhile), the world woken 3 ms before the firmware (as a stalled
    machine's timers may wake them), keep the permit -- judged on the machine's clock, the world's first
    cycle found the outputs 60 ms old; the firmware frozen alone for 60 ms while the world runs is a dead
    firmware, and the permit drops."""
    ep = json.loads((orr.run_dir / "endpoints.json").read_text())
    world_pid, fw_pid = int(ep["world_pid"]), int(ep["firmware"]["pid"])
    orr.start_following()
    time.sleep(1.0)
    t0 = orr.world_t()
    _freeze([world_pid, fw_pid], 0.06)
    time.sleep(0.5)
    drops = [e for e in orr.record().events("permit", after=t0) if e["value"] is False]
    assert not drops, f"a stall of world and firmware together dropped the permit: {drops}"
    t1 = orr.world_t()
    _freeze([fw_pid], 0.06)
    time.sleep(0.5)
    drops = [e for e in orr.record().events("permit", after=t1) if e["value"] is False]
    assert drops and "stale" in drops[0].get("why", ""), f"a firmware frozen alone kept the permit: {drops}"
