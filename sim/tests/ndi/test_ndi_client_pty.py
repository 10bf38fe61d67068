"""Polaris (Vicra) over a pty, driven by the real scikit-surgerynditracker ``polaris`` client."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import numpy as np
import pytest
from raess_sim.ndi import NDISim, Occlusion
from raess_sim.ndi.poses import make_pose

from conftest import pose_errors

TOOLS = ["instrument", "endoscope", "reference"]


def polaris(link: str | Path, roms: list[str]) -> dict[str, object]:
    return {"tracker type": "polaris", "serial port": str(link), "romfiles": roms}


def assert_tracks(sim: NDISim, result: dict, ntools: int) -> None:
    assert result["ok"], result.get("tb")
    frames = result["frames"]
    assert result["handles"] == list(range(1, ntools + 1))
    pos, rot = pose_errors(sim, result, TOOLS[:ntools])
    assert len(pos) == ntools * len(frames), "every tool visible in every frame"
    assert max(pos) < 1.5, max(pos)
    assert max(rot) < 0.5, max(rot)
    numbers = [f["frame"][0] for f in frames]
    assert all(b >= a for a, b in itertools.pairwise(numbers)), numbers
    assert numbers[-1] > numbers[0]
    assert all(n % 3 == 0 for n in numbers), "a new pose every third 60 Hz frame (20 Hz)"
    print(
        f"max |pos error| {max(pos):.3f} mm, RMS {np.sqrt(np.mean(np.square(pos))):.3f} mm, max rot {max(rot):.3f} deg"
    )


@pytest.mark.timeout(60)
def test_polaris_bx_over_pty(pty_server, run_client, roms) -> None:
    sim, link = pty_server()
    result = run_client(polaris(link.link, roms[:2]), frames=20, period=0.03)
    assert result["capture"] == "BX:0801"
    assert_tracks(sim, result, 2)


@pytest.mark.timeout(60)
def test_polaris_tx_over_pty_three_tools(pty_server, run_client, roms) -> None:
    sim, link = pty_server(firmware="Polaris Spectra Rev 007")  # in the client's TX list
    result = run_client(polaris(link.link, roms), frames=20, period=0.03)
    assert result["capture"] == "TX:0801"
    assert_tracks(sim, result, 3)


@pytest.mark.timeout(60)
def test_bx_with_three_visible_tools_hits_ndicapi_issue_46(pty_server, run_client, roms) -> None:
    """Known client bug (PlusToolkit/ndicapi#46): ndiCommand returns the binary BX reply as a UTF-8
    string; with 3 visible tools the body length (129 = 0x81) is not valid UTF-8, so get_frame raises.
    A real Vicra does the same; the host must use TX (or patch the client) for 3 tools."""
    _, link = pty_server()
    result = run_client(polaris(link.link, roms), frames=3)
    assert not result["ok"]
    assert (result["stage"], result["error"]) == ("frames", "UnicodeDecodeError")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("firmware", [None, "Polaris Spectra Rev 007"], ids=["BX", "TX"])
def test_occlusion_shows_as_nan(pty_server, run_client, roms, firmware) -> None:
    # windows end and start between 20 Hz ticks, so no tick sits on a boundary
    schedule = [Occlusion("instrument", k * 0.4 - 0.025, k * 0.4 + 0.175) for k in range(100)]
    sim, link = pty_server(occlusions=schedule, firmware=firmware)
    result = run_client(polaris(link.link, roms[:2]), frames=40, period=0.025)
    assert result["ok"], result.get("tb")
    seen = {True: 0, False: 0}
    for frame in result["frames"]:
        t = sim.time_of_frame(int(frame["frame"][0]))
        hidden = ((t + 0.025) % 0.4) < 0.2
        instrument, endoscope = (np.array(m) for m in frame["tracking"])
        assert np.isnan(instrument[:3]).all() == hidden, (t, instrument)
        assert not np.isnan(endoscope).any()
        seen[hidden] += 1
    assert seen[True] and seen[False], seen


@pytest.mark.timeout(60)
def test_out_of_volume_is_missing(pty_server, run_client, roms) -> None:
    too_near = make_pose((0, 0, 0), (0.0, 0.0, -400.0))  # Vicra volume starts at 557 mm

    def source(tool: str, t: float):
        return too_near if tool == "instrument" else make_pose((0, 0, 0), (0.0, 0.0, -1000.0))

    _, link = pty_server(pose_source=source)
    result = run_client(polaris(link.link, roms[:2]), frames=5)
    assert result["ok"], result.get("tb")
    for frame in result["frames"]:
        assert np.isnan(np.array(frame["tracking"][0])[:3]).all()
        assert np.allclose(np.array(frame["tracking"][1])[:3, 3], (0, 0, -1000), atol=1.5)


@pytest.mark.timeout(60)
def test_cli_pty(cli_server, run_client, roms, tmp_path) -> None:
    link = tmp_path / "cli.pty"
    _, line = cli_server("--pty-link", str(link), "--seed", "7")
    assert line.startswith("ndi pty: /dev/pts/")
    assert os.readlink(link) == line.split(": ", 1)[1]
    result = run_client(polaris(link, roms[:2]), frames=10)
    assert result["capture"] == "BX:0801"
    assert_tracks(NDISim(), result, 2)  # same default scene and frame numbering as the CLI's


@pytest.mark.timeout(60)
def test_pty_serves_a_second_client(pty_server, run_client, roms) -> None:
    sim, link = pty_server()
    for _ in range(2):
        assert_tracks(sim, run_client(polaris(link.link, roms[:1]), frames=3), 1)
