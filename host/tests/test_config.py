"""config/raess.toml loads, validates, and rejects bad values with an error naming the key."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import pytest
from raess import paths
from raess.config import ConfigError, firmware_parameters, load_config, tissue_profiles, validate
from raess.protocol import config_params

RAW = tomllib.loads(paths.config_path().read_text())


def test_repo_config_is_valid() -> None:
    cfg = load_config()
    assert cfg["firmware"]["tick_hz"] == 1000
    assert cfg.profile(cfg.default_profile_index)["name"] == cfg["firmware"]["default_profile"]


def test_table2_thresholds() -> None:
    # paper 1 Table 2: maximum contact/deformation forces, and the upper ends of the open-sinus ranges
    cfg = load_config()
    expected = {
        "vestibule": 9.7885,
        "soft-tissue": 8.4384,
        "bone-tissue": 10.2845,
        "mucosa": 3.5628,
        "inferior-turbinate": 8.4384,
        "middle-turbinate": 7.0300,
        "superior-turbinate": 5.6245,
        "frontal-sinus": 12.0,
        "ethmoidal-sinus": 26.0,
        "maxillary-sinus": 10.0,
        "sphenoid-sinus": 22.0,
    }
    assert {t["name"]: t["eps_high_n"] for t in cfg["tissue"]} == expected
    for t in tissue_profiles(cfg):
        assert t.eps_low_raw < t.eps_high_raw


def mutate(path: str, value: object) -> dict:
    data = copy.deepcopy(RAW)
    node = data
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if p.isdigit() else node[p]
    node[parts[-1]] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "named"),
    [
        ("firmware.host_timeout_ms", 5000, "firmware.host_timeout_ms"),
        ("firmware.host_timeout_ms", "100", "firmware.host_timeout_ms"),
        ("firmware.pedal_debounce_ms", 0, "firmware.pedal_debounce_ms"),
        ("bus.serial_baud", 123, "bus.serial_baud"),
        ("fixture.position.k1", 1.2, "fixture.position.k1"),
        ("fixture.orientation.k1", 1.0, "fixture.orientation"),
        ("tissue.7.eps_low_n", 5.0, "tissue[7]"),
        ("firmware.default_profile", "cartilage", "firmware.default_profile"),
        ("fixture.speed_law", "cubic", "fixture.speed_law"),
        ("firmware.imu.forgetting", 1.5, "firmware.imu.forgetting"),
        ("bus.timeouts_ms.Force", 1, "bus.timeouts_ms.Force"),
        ("tracking.dead_zone_low_mm", 40.0, "tracking.dead_zone_low_mm"),
    ],
)
def test_bad_value_is_an_error_naming_the_key(path: str, value: object, named: str) -> None:
    with pytest.raises(ConfigError) as exc:
        validate(mutate(path, value))
    assert named in str(exc.value)


def test_unknown_key_is_rejected() -> None:
    data = copy.deepcopy(RAW)
    data["firmware"]["host_timeout"] = 100
    with pytest.raises(ConfigError, match="host_timeout"):
        validate(data)


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[firmware\nx=1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_every_dbc_config_param_is_a_config_key() -> None:
    params = firmware_parameters(load_config())
    assert [p.param_id for p in params] == [p.param_id for p in config_params()]
    for p in params:
        assert p.raw_min <= p.raw_default <= p.raw_max, p
        # the schema's valid range must fit in what the wire can carry
        wire = next(w for w in config_params() if w.param_id == p.param_id)
        assert wire.wire_min <= p.raw_min * p.scale and p.raw_max * p.scale <= wire.wire_max + 1e-9, p
