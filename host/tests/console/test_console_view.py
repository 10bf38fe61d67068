"""Pure parts of the console: banner, force-bar marks, parameter validation, robustness to missing keys."""

from __future__ import annotations

import pytest
from raess.config import Config, firmware_parameters
from raess.console import view
from raess.console.bars import ForceBar
from raess.console.demo import sample_status
from raess.console.params import ParamError, choices_from, validate

pytestmark = pytest.mark.timeout(30)


@pytest.mark.parametrize(
    ("mode", "css", "word"),
    [("FOLLOW", "-follow", "FOLLOWING"), ("HOLD", "-hold", "HOLD"), ("STOPPED", "-stopped", "STOPPED"),
     ("CLEANING", "-cleaning", "CLEANING"), ("WEIRD", "-unknown", "UNKNOWN MODE")],
)  # fmt: skip
def test_banner_class_per_mode(cfg: Config, mode: str, css: str, word: str) -> None:
    b = view.banner({**sample_status(cfg), "mode": mode, "reason": "why"}, connected=True)
    assert b.css_class == css
    assert b.text.startswith(word)
    assert "why" in b.text


def test_stopped_banner_names_host_firmware_and_robot_reasons(cfg: Config) -> None:
    s = sample_status(cfg, "STOPPED")
    s["reason"] = "firmware stop"
    s["firmware"].update(reason="FORCE_HIGH", latched=True)
    s["robot"]["safety"] = "PROTECTIVE_STOP"
    b = view.banner(s, connected=True)
    assert b.css_class == "-stopped"
    for part in ("firmware stop", "FORCE_HIGH", "PROTECTIVE_STOP", "latched"):
        assert part in b.text
    assert view.latched_reason(s) == "FORCE_HIGH"


def test_lost_banner_overrides_the_last_mode(cfg: Config) -> None:
    b = view.banner(sample_status(cfg), connected=False, silent_s=1.4)
    assert b.css_class == "-lost"
    assert "CONNECTION LOST" in b.text
    assert "1.4 s" in b.text


def test_force_bar_marks_sit_at_the_eps_columns() -> None:
    bar = ForceBar(magnitude=3.0, eps_low=6.0, eps_high=10.0, width=60)
    assert bar.full_scale == pytest.approx(15.0)
    assert (bar.low_col, bar.high_col) == (24, 40)
    text = bar.render().plain
    assert text.index("L") - 1 == 24 and text.index("H") - 1 == 40
    assert text.count("█") == 12  # 3 N of 15 N over 60 columns
    over = ForceBar(magnitude=30.0, eps_low=6.0, eps_high=10.0, width=60)
    assert over.zone_style() == "bold red" and over.high_col == 20  # the scale grows; the marks stay inside


def test_force_bar_falls_back_to_the_configured_profile(cfg: Config) -> None:
    s = sample_status(cfg)
    s["force"] = {"magnitude": 1.0, "profile": "frontal-sinus"}
    profiles = {t["name"]: t for t in cfg["tissue"]}
    bar = view.force_bar_for(s, profiles)
    assert bar is not None and (bar.eps_low, bar.eps_high) == (7.2, 12.0)
    assert view.force_bar_for({"force": {"magnitude": 1.0}}, profiles) is None


@pytest.mark.parametrize(
    "status",
    [{}, {"mode": "HOLD"}, {"robot": "garbage", "allowed": {"limits": [None, {"ratio": "x"}]}, "events": "no"},
     {"tracker": {"tools": None}, "firmware": {"uptime_ms": True}, "force": {"eps_low_n": None}, "imu": {"accel": 3}}],
)  # fmt: skip
def test_renderers_survive_missing_and_odd_keys(cfg: Config, status: dict) -> None:
    for render in (view.robot_text, view.fixture_text, view.tracker_text, view.firmware_text,
                   view.force_text, view.pedals_text, view.loop_text):  # fmt: skip
        assert isinstance(render(status).plain, str)
    assert view.banner(status, connected=True).text


def test_param_validation_uses_the_config_ranges(cfg: Config) -> None:
    choices = choices_from(firmware_parameters(cfg))
    assert validate(choices, "HOST_TIMEOUT_MS", " 200 ") == ("HOST_TIMEOUT_MS", 200.0)
    assert validate(choices, "FORCE_EPS_HIGH", "12.5") == ("FORCE_EPS_HIGH", 12.5)
    for name, text, why in [
        ("HOST_TIMEOUT_MS", "5000", "outside 20 .. 1000"),
        ("HOST_TIMEOUT_MS", "10", "outside"),
        ("HOST_TIMEOUT_MS", "50.5", "whole number"),
        ("IMU_FORGETTING", "1.0", "outside"),
        ("FORCE_EPS_LOW", "abc", "not a number"),
        ("FORCE_EPS_LOW", "nan", "not a finite number"),
        ("NO_SUCH", "1", "unknown parameter"),
    ]:
        with pytest.raises(ParamError, match=why):
            validate(choices, name, text)
