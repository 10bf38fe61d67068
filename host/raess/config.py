"""Load and validate the one configuration, ``config/raess.toml``, against ``config/raess.schema.json``.

A bad value is a :class:`ConfigError` whose message names the key (``firmware.host_timeout_ms: 5000 is
greater than the maximum of 1000``). Firmware parameters (schema ``x-fw-param``) are also exposed in the
DBC's raw units, for the generated firmware header and for ConfigCmd.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema

from raess import paths, protocol


class ConfigError(ValueError):
    """The configuration is unreadable or a value is out of its schema; the message names the key."""


def _key(path: Any) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


class Config(Mapping[str, Any]):
    """A validated configuration: read-only mapping of the TOML plus a few derived values."""

    def __init__(self, data: dict[str, Any], source: Path) -> None:
        self._data = data
        self.source = source

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    @property
    def tissue_names(self) -> list[str]:
        return [t["name"] for t in self._data["tissue"]]

    @property
    def default_profile_index(self) -> int:
        return self.tissue_names.index(self._data["firmware"]["default_profile"])

    def profile(self, name_or_index: str | int) -> dict[str, Any]:
        if isinstance(name_or_index, int):
            return self._data["tissue"][name_or_index]
        try:
            return self._data["tissue"][self.tissue_names.index(name_or_index)]
        except ValueError:
            raise ConfigError(f"tissue: no profile named {name_or_index!r} (have {self.tissue_names})") from None

    def timeout_s(self, message_name: str) -> float:
        return self._data["bus"]["timeouts_ms"][message_name] / 1000.0


def load_schema() -> dict[str, Any]:
    return json.loads(paths.schema_path().read_text())


def load_config(path: str | Path | None = None) -> Config:
    """Read, validate and return the configuration (default: the repo's ``config/raess.toml``)."""
    source = Path(path) if path else paths.config_path()
    try:
        data = tomllib.loads(source.read_text())
    except OSError as exc:
        raise ConfigError(f"{source}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    return validate(data, source)


def validate(data: dict[str, Any], source: Path = Path("<memory>")) -> Config:
    validator = jsonschema.Draft202012Validator(load_schema())
    errors = sorted(validator.iter_errors(data), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        lines = [f"{_key(e.absolute_path)}: {e.message}" for e in errors]
        raise ConfigError(f"{source}: invalid configuration:\n  " + "\n  ".join(lines))
    _check_relations(data, source)
    return Config(data, source)


def _check_relations(d: dict[str, Any], source: Path) -> None:
    """Rules a JSON schema cannot state: orderings between keys and references by name."""
    problems = []
    names = [t["name"] for t in d["tissue"]]
    if len(set(names)) != len(names):
        problems.append("tissue: profile names must be unique")
    for i, t in enumerate(d["tissue"]):
        if not t["eps_low_n"] < t["eps_high_n"]:
            problems.append(f"tissue[{i}] ({t['name']}): eps_low_n must be below eps_high_n")
        if t["eps_high_n"] - t["eps_low_n"] <= d["firmware"]["force"]["hysteresis_n"]:
            problems.append(
                f"tissue[{i}] ({t['name']}): eps_high_n - eps_low_n must exceed firmware.force.hysteresis_n"
            )
    if d["firmware"]["default_profile"] not in names:
        problems.append(f"firmware.default_profile: {d['firmware']['default_profile']!r} is not a tissue name {names}")
    for part in ("position", "orientation", "axis_line"):
        k = d["fixture"][part]
        if not k["k1"] < k["k2"]:
            problems.append(f"fixture.{part}: k1 must be below k2")
    if not d["fixture"]["vlim_mm_s"] < d["fixture"]["v0_mm_s"]:
        problems.append("fixture.vlim_mm_s: must be below fixture.v0_mm_s")
    if not d["tracking"]["dead_zone_low_mm"] < d["tracking"]["dead_zone_high_mm"]:
        problems.append("tracking.dead_zone_low_mm: must be below tracking.dead_zone_high_mm")
    imu = d["firmware"]["imu"]
    if imu["meas_noise_min"] > imu["meas_noise_init"]:
        problems.append("firmware.imu.meas_noise_min: must not exceed firmware.imu.meas_noise_init")
    e2e = d["e2e"]
    for k in ("min_ok_init", "min_ok_invalid", "max_error_valid"):
        if e2e[k] > e2e["window_size"]:
            problems.append(f"e2e.{k}: must not exceed e2e.window_size")
    if problems:
        raise ConfigError(f"{source}: invalid configuration:\n  " + "\n  ".join(problems))


# ---- firmware parameters ----------------------------------------------------------------------


@dataclass(frozen=True)
class FirmwareParameter:
    """A firmware parameter in the DBC's raw units (value = raw * scale)."""

    param_id: int
    name: str  # ParamId value name in the DBC, e.g. "FORCE_EPS_HIGH"
    signal: str  # multiplexed ConfigCmd signal, e.g. "ForceEpsHigh"
    key: str  # where it lives in the TOML, e.g. "firmware.host_timeout_ms"
    scale: float
    unit: str
    value: float
    raw_default: int
    raw_min: int
    raw_max: int

    def to_raw(self, value: float) -> int:
        return round(value / self.scale)


def _schema_fw_params(node: dict[str, Any], path: list[str]) -> Iterator[tuple[str, list[str], dict[str, Any]]]:
    if "x-fw-param" in node:
        yield node["x-fw-param"], path, node
    for name, child in node.get("properties", {}).items():
        yield from _schema_fw_params(child, [*path, name])
    if "items" in node:
        yield from _schema_fw_params(node["items"], [*path, "[]"])


def _raw_bounds(prop: dict[str, Any], scale: float) -> tuple[int, int]:
    # a small epsilon keeps 0.1 / 0.0001 style divisions from landing one raw step off
    if "exclusiveMinimum" in prop:
        lo = math.floor(prop["exclusiveMinimum"] / scale + 1e-9) + 1
    else:
        lo = math.ceil(prop.get("minimum", 0) / scale - 1e-9)
    if "exclusiveMaximum" in prop:
        hi = math.ceil(prop["exclusiveMaximum"] / scale - 1e-9) - 1
    else:
        hi = math.floor(prop["maximum"] / scale + 1e-9)
    return lo, hi


def firmware_parameters(cfg: Config) -> list[FirmwareParameter]:
    """Every ConfigCmd parameter with its default (for tissue thresholds: the default profile's) and range.

    Raises :class:`ConfigError` if the schema and the DBC disagree on the set of firmware parameters.
    """
    by_name = {p.name: p for p in protocol.config_params()}
    found: dict[str, FirmwareParameter] = {}
    for name, path, prop in _schema_fw_params(load_schema(), []):
        if name not in by_name:
            raise ConfigError(f"schema {'.'.join(path)}: x-fw-param {name!r} is not a ConfigCmd ParamId in the DBC")
        sig = by_name[name]
        if path[0] == "tissue":
            key = f"tissue[{cfg.default_profile_index}].{path[-1]}"
            value = cfg.profile(cfg.default_profile_index)[path[-1]]
        else:
            key = ".".join(path)
            node: Any = cfg
            for part in path:
                node = node[part]
            value = node
        lo, hi = _raw_bounds(prop, sig.scale)
        found[name] = FirmwareParameter(
            sig.param_id, name, sig.signal, key, sig.scale, sig.unit, value, round(value / sig.scale), lo, hi
        )
    missing = set(by_name) - set(found)
    if missing:
        raise ConfigError(f"DBC ConfigCmd parameters with no x-fw-param key in the schema: {sorted(missing)}")
    return sorted(found.values(), key=lambda p: p.param_id)


@dataclass(frozen=True)
class TissueProfile:
    index: int
    name: str
    eps_low_raw: int  # DBC raw units of ForceEpsLow (0.1 mN)
    eps_high_raw: int
    v_slow_mm_s: float


def tissue_profiles(cfg: Config) -> list[TissueProfile]:
    params = {p.name: p for p in firmware_parameters(cfg)}
    lo, hi = params["FORCE_EPS_LOW"], params["FORCE_EPS_HIGH"]
    return [
        TissueProfile(i, t["name"], lo.to_raw(t["eps_low_n"]), hi.to_raw(t["eps_high_n"]), t["v_slow_mm_s"])
        for i, t in enumerate(cfg["tissue"])
    ]
