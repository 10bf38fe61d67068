"""``raess plan`` (raess.planning.cli) end to end on a synthetic CT written as NIfTI."""

from __future__ import annotations

import json
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
from ct_samples import tube_phantom
from raess.planning import cli


@pytest.fixture
def nifti(tmp_path: Path) -> tuple[Path, tuple[int, int, int], tuple[int, int, int]]:
    hu, s, t = tube_phantom()
    f = tmp_path / "tube.nii.gz"
    nib.save(nib.Nifti1Image(hu.transpose(2, 1, 0), np.diag([0.6, 0.7, 1.1, 1.0])), f)
    return f, s, t


def args(*a: str) -> list[str]:
    return [*a, "--no-progress"]


@pytest.mark.timeout(60)
def test_plan_writes_json_and_csv_in_ct_and_robot_frames(nifti, tmp_path: Path, capsys) -> None:
    f, s, t = nifti
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T[:3, 3] = [100.0, 0.0, -50.0]
    (tmp_path / "T.json").write_text(json.dumps({"T_robot_ct": T.tolist()}))
    out = tmp_path / "out"
    start, target = ",".join(map(str, s)), ",".join(map(str, t))
    rc = cli.main(args(str(f), "--start", start, "--target", target, "--units", "voxel", "--scope-diameter-mm", "2",
                       "--out", str(out), "--transform", str(tmp_path / "T.json")))  # fmt: skip
    assert rc == 0, capsys.readouterr().err
    rec = json.loads((out / "path.json").read_text())
    mm = np.array(rec["path"]["mm"])
    np.testing.assert_allclose(mm[0], np.array(s) * [0.6, 0.7, 1.1])
    assert rec["path"]["voxel"][-1] == list(t)
    assert rec["min_clearance_mm"] >= 1.0 and rec["collision_check"]["collisions"] == 0
    np.testing.assert_allclose(np.array(rec["robot"]["path_mm"]), mm @ T[:3, :3].T + T[:3, 3])
    assert rec["length_mm"] == pytest.approx(np.linalg.norm(np.diff(mm, axis=0), axis=1).sum())
    rows = (out / "path.csv").read_text().splitlines()
    assert rows[0].startswith("index,x_mm,y_mm,z_mm,i,j,k,clearance_mm,robot_x_mm") and len(rows) == len(mm) + 1
    # the same in millimetres
    a, b = (",".join(f"{x:.3f}" for x in p) for p in (mm[0], mm[-1]))
    rc = cli.main(args(str(f), "--start", a, "--target", b, "--scope-diameter-mm", "2", "--out", str(tmp_path / "o2")))
    assert rc == 0
    assert json.loads((tmp_path / "o2" / "path.json").read_text())["path"]["mm"] == rec["path"]["mm"]


@pytest.mark.timeout(60)
def test_plan_failures_are_explained(nifti, tmp_path: Path, capsys) -> None:
    f, s, t = nifti
    rc = cli.main(args(str(f), "--start", "0,0,5", "--target", ",".join(map(str, t)), "--units", "voxel",
                       "--out", str(tmp_path)))  # fmt: skip
    assert rc == 1 and "no path (start-in-tissue)" in capsys.readouterr().err
    rc = cli.main(args(str(f), "--start", ",".join(map(str, s)), "--target", ",".join(map(str, t)), "--units",
                       "voxel", "--scope-diameter-mm", "40", "--out", str(tmp_path)))  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 1 and "too narrow" in err and "widest scope that can pass is" in err and "narrowest at voxel" in err
    bad = tmp_path / "bad.inv3"
    bad.write_bytes(b"junk")
    rc = cli.main(args(str(bad), "--start", "1,1,1", "--target", "2,2,2", "--out", str(tmp_path)))
    assert rc == 2 and "bad.inv3: cannot read the archive" in capsys.readouterr().err
    (tmp_path / "T.json").write_text("[[1, 0], [0, 1]]")
    rc = cli.main(args(str(f), "--start", "1,1,1", "--target", "2,2,2", "--out", str(tmp_path), "--transform",
                       str(tmp_path / "T.json")))  # fmt: skip
    assert rc == 2 and "T.json: expected a finite 4x4 matrix" in capsys.readouterr().err
