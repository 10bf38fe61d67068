"""Procedures through the running control loop (raess.procedures.service) on a simulated clock: the power-on
clear clears nothing but the power-on stop, and every procedure move is held to the loop's precedence (stop,
stale inputs, the left pedal) and to the force layer and the bring-up limits."""

from __future__ import annotations

import numpy as np
import pytest
from loop_rig import SteppedRuntime, script, stepped_runtime
from raess.control.modes import Status
from raess.control.sources import WorkspaceError
from raess.procedures.service import BringUpHalted, ProcedureError, Service

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def rt(tmp_path):
    r = stepped_runtime(tmp_path)
    r.start()
    yield r
    r.close()
    r.firmware.link.close()


def goal(rt: SteppedRuntime, dx_mm: float) -> np.ndarray:
    from raess.geometry import rotvec_to_matrix

    pose = rt.robot.read().tcp_pose
    g = np.eye(4)
    g[:3, :3] = rotvec_to_matrix(pose[3:])
    g[:3, 3] = pose[:3] * 1000.0 + (dx_mm, 0.0, 0.0)
    return g


def speeds_mm_s(rt: SteppedRuntime) -> np.ndarray:
    p = np.array([s[:3] for s in rt.robot.servo]) * 1000.0
    return np.linalg.norm(np.diff(p, axis=0), axis=1) / rt.loop.period


def test_the_power_on_clear_asks_for_power_on_only(rt) -> None:
    fw = rt.firmware
    fw.stop("POWER_ON")

    def firmware_clears(r: SteppedRuntime) -> None:
        if any(c["ClearReason"] == "POWER_ON" for c in fw.commands("StopClearReq")):
            fw.clear()

    rt.on_cycle = firmware_clears
    Service(rt).clear_power_on_stop()
    asked = {str(c["ClearReason"]) for c in fw.commands("StopClearReq")}
    assert asked == {"POWER_ON"}


@pytest.mark.parametrize("latched", ["HOST_LOST", "OPERATOR_STOP", "FORCE_HIGH"])
def test_any_other_latched_stop_halts_bring_up_and_is_never_cleared(rt, latched: str) -> None:
    """A stop a crashed host, the operator or the force layer left latched is the operator's to clear."""
    rt.firmware.stop(latched)
    rt.run(0.1)
    with pytest.raises(BringUpHalted, match=latched):
        Service(rt).clear_power_on_stop()
    rt.run(1.0)
    assert not rt.firmware.commands("StopClearReq")
    events = (rt.session.dir / "events.jsonl").read_text()
    assert '"bringup_halted"' in events and latched in events


def test_without_halting_bring_up_waits_for_the_operator_then_goes_on(rt) -> None:
    fw = rt.firmware
    fw.stop("HOST_LOST")
    ticks = script(rt, {int(2.0 / rt.loop.period): fw.clear})  # the operator clears after two seconds
    Service(rt, halt_on_stop=False).clear_power_on_stop()
    assert ticks["n"] >= int(2.0 / rt.loop.period)
    assert not fw.commands("StopClearReq")


def test_a_procedure_move_arrives_through_the_loop_within_the_bring_up_speed(rt) -> None:
    rt.run(0.1)
    g = goal(rt, 30.0)
    Service(rt).move_to(g)
    assert np.linalg.norm(rt.robot.tcp[:3] * 1000.0 - g[:3, 3]) < 0.01
    v = speeds_mm_s(rt)
    assert v.max() <= min(rt.bringup.speed_mm_s, rt.cfg["fixture"]["v0_mm_s"]) + 1e-6
    assert rt.loop.source is None  # taken out once done
    lines = (rt.session.dir / "commands.jsonl").read_text().splitlines()
    assert all('"cycle": ' in x for x in lines)
    assert any('"source": "procedure move"' in x for x in lines)


def test_a_procedure_move_in_the_slow_zone_is_at_most_v_s(rt) -> None:
    rt.firmware.zone = "SLOW"
    rt.run(0.1)
    Service(rt).move_to(goal(rt, 10.0))
    v_s = rt.cfg.profile(rt.profile_name)["v_slow_mm_s"]
    assert speeds_mm_s(rt).max() <= v_s + 1e-6


def test_a_procedure_move_waits_for_the_left_pedal(rt) -> None:
    fw = rt.firmware
    fw.left = 0
    rt.run(0.1)
    script(rt, {int(1.0 / rt.loop.period): lambda: setattr(fw, "left", 1)})  # pressed after one second
    t0 = rt.clock.t
    Service(rt).move_to(goal(rt, 5.0))
    assert rt.robot.servo_t and min(rt.robot.servo_t) >= t0 + 1.0 - 1e-6  # nothing moved before the press


def test_a_stop_during_a_move_ends_it_with_the_reason_and_sends_nothing_after(rt) -> None:
    fw = rt.firmware
    rt.run(0.1)
    script(rt, {40: lambda: fw.stop("FORCE_HIGH")})  # midway
    with pytest.raises(ProcedureError, match=r"firmware stop: FORCE_HIGH.*safeguard stop.*FORCE_HIGH"):
        Service(rt).move_to(goal(rt, 30.0))
    n = len(rt.robot.servo)
    rt.run(1.0)
    assert len(rt.robot.servo) == n and rt.loop.status is Status.FIRMWARE_STOP
    assert not fw.commands("StopClearReq")  # nobody clears it


def test_without_halting_a_stopped_move_resumes_after_the_operators_clear(rt) -> None:
    fw = rt.firmware
    rt.run(0.1)
    script(rt, {40: lambda: fw.stop("OPERATOR_STOP"), 40 + int(1.5 / rt.loop.period): fw.clear})
    g = goal(rt, 30.0)
    Service(rt, halt_on_stop=False).move_to(g)
    assert np.linalg.norm(rt.robot.tcp[:3] * 1000.0 - g[:3, 3]) < 0.01
    stopped = [t for t in rt.robot.servo_t if 40 * rt.loop.period + 0.02 < t - rt.robot.servo_t[0] < 1.4]
    assert not stopped  # no command while it was stopped


def test_a_goal_outside_the_workspace_box_is_refused_before_anything_moves(rt) -> None:
    rt.run(0.1)
    with pytest.raises(WorkspaceError, match="workspace box"):
        Service(rt).move_to(goal(rt, rt.bringup.workspace_half_mm + 5.0))
    assert not rt.robot.servo


def test_force_frames_that_stop_hold_the_loop(rt) -> None:
    rt.run(0.1)
    assert rt.loop.status is not Status.FORCE_STALE
    rt.firmware.zone = None
    rt.run(0.2)
    assert rt.loop.status is Status.FORCE_STALE
