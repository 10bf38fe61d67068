"""Loading a planned path: every case that must not be executed is refused with its reason, and nothing is
installed (the loop keeps its policy and fixtures: the robot does not move); a good plan is mapped through
the registration and guarded by the CT fixture."""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from raess.config import load_config
from raess.control.modes import Mode
from raess.control.path_follow import PathFollower
from raess.control.path_loading import PathExecution
from raess.fixtures.base import EndoscopeState, FixtureSet
from raess.planning.loaders import load_ct
from raess.planning.output import write_plan
from raess.planning.planner import PlanOptions, plan
from raess.planning.synthetic_ct import START_VOXEL, TARGET_VOXEL, write_nasal_ct
from raess.procedures.planned_path import PathLoadError, prepare_path, read_plan

pytestmark = pytest.mark.timeout(120)
CFG = load_config()
RADIUS = CFG["endoscope"]["diameter_mm"] / 2


def rigid(angle_deg: float, t: tuple[float, float, float]) -> np.ndarray:
    a = np.radians(angle_deg)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


T_ROBOT_CT = rigid(20.0, (300.0, -50.0, 120.0))


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("plans")
    ct = write_nasal_ct(d / "nasal.nii.gz")
    vol = load_ct(ct)
    good = plan(vol, START_VOXEL, TARGET_VOXEL, PlanOptions(2 * RADIUS, cost_weight=5.0))
    # a plan for a 1 mm scope to a point 1 mm from the chamber's wall: fine for that scope, not for ours
    thin = plan(vol, START_VOXEL, (66, 40, 15), PlanOptions(1.0))
    out = {"good": write_plan(good, d / "good")["json"], "thin": write_plan(thin, d / "thin")["json"]}
    rec = json.loads(out["good"].read_text())
    rec["path"]["mm"].append([0.0, 0.0, 500.0])
    rec["path"]["voxel"].append([40, 40, 725])
    (d / "outside.json").write_text(json.dumps(rec))
    out["outside"] = d / "outside.json"
    rec = json.loads(out["good"].read_text())
    rec["ct"]["shape_xyz"] = [80, 80, 121]
    (d / "other_ct.json").write_text(json.dumps(rec))
    out["other_ct"] = d / "other_ct.json"
    (d / "garbage.json").write_text("{ this is not json")
    out["garbage"] = d / "garbage.json"
    (d / "wrong.json").write_text(json.dumps({"path": {"mm": [[0, 0], [1, 1]], "voxel": [[0, 0], [1, 1]]}, "ct": {}}))
    out["wrong"] = d / "wrong.json"
    rec = json.loads(out["good"].read_text())
    rec["robot"] = {"T_robot_ct": T_ROBOT_CT.tolist()}
    (d / "embedded.json").write_text(json.dumps(rec))
    out["embedded"] = d / "embedded.json"
    return out


@pytest.mark.parametrize(
    ("case", "T", "message"),
    [
        ("missing", T_ROBOT_CT, r"cannot read the path file"),
        ("garbage", T_ROBOT_CT, r"not a JSON file"),
        ("wrong", T_ROBOT_CT, r"not a `raess plan` path record"),
        ("good", None, r"no CT registration"),
        ("outside", T_ROBOT_CT, r"path point \d+ at .* is outside the CT \(80, 80, 120\)"),
        ("other_ct", T_ROBOT_CT, r"not the same CT"),
        ("thin", T_ROBOT_CT, r"closer than this robot's scope radius 2.00 mm .* made for a 1 mm scope"),
    ],
)
def test_refusals_name_the_problem(plans, tmp_path: Path, case: str, T, message: str) -> None:
    file = plans.get(case, tmp_path / "no-such.json")
    with pytest.raises(PathLoadError, match=message):
        prepare_path(file, CFG, procedure_T=T)


def test_a_non_rigid_registration_is_refused(plans) -> None:
    with pytest.raises(PathLoadError, match="CT registration unusable"):
        prepare_path(plans["good"], CFG, procedure_T=np.diag([2.0, 1, 1, 1]))


def test_a_good_plan_is_mapped_and_guarded_by_the_ct_fixture(plans) -> None:
    prep = prepare_path(plans["good"], CFG, procedure_T=T_ROBOT_CT)
    pf = read_plan(plans["good"])
    np.testing.assert_allclose(prep.path_robot_mm, pf.path_mm @ T_ROBOT_CT[:3, :3].T + T_ROBOT_CT[:3, 3])
    assert prep.min_clearance_mm >= RADIUS and prep.speed_mm_s == CFG["planning"]["execution_speed_mm_s"]
    fx = prep.ct_fixture
    mid = prep.path_robot_mm[len(prep.path_robot_mm) // 2]
    assert fx.limit(EndoscopeState(mid, np.array([0, 0, 1.0]))).speed_mm_s > prep.speed_mm_s
    # 3 mm off the passage's axis, sideways in the CT: the scope's surface is in the mucosa
    side = mid + T_ROBOT_CT[:3, :3] @ np.array([0.0, 3.5, 0.0])
    assert fx.limit(EndoscopeState(side, np.array([0, 0, 1.0]))).layer == "danger"
    # the embedded transform of `raess plan --transform` is used when there is no other
    assert prepare_path(plans["embedded"], CFG).registration_source == "the plan's T_robot_ct"


class FakeRuntime:
    """What PathExecution touches on the host runtime."""

    def __init__(self, mode: Mode, tip: np.ndarray) -> None:
        self.cfg = CFG
        self.fixtures = FixtureSet([])
        self.loop = SimpleNamespace(mode=mode, policy="follow-the-instrument", period=1 / 125)
        self.robot = SimpleNamespace(read=lambda: SimpleNamespace(tcp_mm=tip))
        self.recorded: list[tuple[str, dict]] = []
        self.session = SimpleNamespace(event=lambda kind, **kw: self.recorded.append((kind, kw)))

    def event(self, kind: str, text: str) -> None:
        self.recorded.append((kind, {"text": text}))


def load(ex: PathExecution, **cmd) -> dict:
    replies: list[dict] = []
    ex.request({"cmd": "load_path", **cmd}, replies.append)
    deadline = time.monotonic() + 60
    while not replies and time.monotonic() < deadline:
        ex.poll()
        time.sleep(0.01)
    assert len(replies) == 1
    return replies[0]


def above_start() -> np.ndarray:
    return T_ROBOT_CT[:3, :3] @ np.array([0.0, 0.0, 30.0]) + T_ROBOT_CT[:3, 3]  # 30 mm in front of the nostril


@pytest.mark.parametrize("case", ["missing", "moving"])
def test_a_refused_load_installs_nothing(plans, tmp_path: Path, case: str) -> None:
    rt = FakeRuntime(Mode.FOLLOW if case == "moving" else Mode.HOLD, above_start())
    ex = PathExecution(rt)  # type: ignore[arg-type]
    ex.ct_registration = None if case == "no-registration" else T_ROBOT_CT
    file = {"missing": tmp_path / "nope.json", "thin": plans["thin"]}.get(case, plans["good"])
    r = load(ex, file=str(file))
    assert r["ok"] is False and r["reply"].startswith("path refused: ")
    assert rt.loop.policy == "follow-the-instrument" and rt.fixtures.fixtures == [] and ex.follower is None
    assert ("path_refused" in [k for k, _ in rt.recorded]) and ex.status() is None
    if case == "moving":
        assert "release the left pedal" in r["reply"]


def test_load_then_unload(plans) -> None:
    rt = FakeRuntime(Mode.HOLD, above_start())
    ex = PathExecution(rt)  # type: ignore[arg-type]
    ex.ct_registration = T_ROBOT_CT
    r = load(ex, file=str(plans["good"]))
    assert r["ok"] and "hold the left pedal" in r["reply"]
    assert isinstance(rt.loop.policy, PathFollower) and [f.name for f in rt.fixtures.fixtures] == ["ct"]
    assert rt.loop.policy.approach_mm == pytest.approx(30.0, abs=1e-4)
    assert ex.status()["progress_mm"] == 0.0 and ex.status()["in_approach"]
    replies: list[dict] = []
    ex.unload(replies.append)
    assert replies[0]["ok"] and rt.loop.policy == "follow-the-instrument" and rt.fixtures.fixtures == []
