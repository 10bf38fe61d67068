#!/usr/bin/env python3
"""Check build/gen/raess_config.h against config/raess.toml, read independently of the generator
(tomllib for plain keys; raess.config only for the schema-derived parameter ranges)."""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
from pathlib import Path

from raess.config import firmware_parameters, load_config


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--header", required=True)
    args = ap.parse_args()
    text = Path(args.header).read_text()
    defs = dict(re.findall(r"^#define (RAESS_\w+) (-?\d+)L?$", text, re.M))
    toml = tomllib.loads(Path(args.config).read_text())
    cfg = load_config(args.config)
    expect = {
        "RAESS_CFG_TICK_HZ": toml["firmware"]["tick_hz"],
        "RAESS_CFG_IMU_RATE_HZ": toml["firmware"]["imu_rate_hz"],
        "RAESS_CFG_SERIAL_BAUD": toml["bus"]["serial_baud"],
        "RAESS_CFG_DEFAULT_PROFILE": [t["name"] for t in toml["tissue"]].index(toml["firmware"]["default_profile"]),
        "RAESS_CFG_SIM_IO_OUTPUT_REFRESH_MS": toml["sim_io"]["output_refresh_ms"],
        "RAESS_CFG_PEDAL_DEBOUNCE_MS": toml["firmware"]["pedal_debounce_ms"],
        "RAESS_CFG_HOST_TIMEOUT_MS": toml["firmware"]["host_timeout_ms"],
        "RAESS_CFG_IMU_GATE_RELEASE": toml["firmware"]["imu"]["gate_release"],
        "RAESS_CFG_FORCE_HYSTERESIS": round(toml["firmware"]["force"]["hysteresis_n"] / 0.0001),
        "RAESS_CFG_TISSUE_COUNT": len(toml["tissue"]),
        "RAESS_CFG_FORCE_ADC_FULL_SCALE_RAW": round(toml["firmware"]["force"]["adc_full_scale_n"] / 0.0001),
    }
    for k in ("window_size", "min_ok_init", "min_ok_invalid", "max_error_valid", "max_delta_counter"):
        expect[f"RAESS_CFG_E2E_{k.upper()}"] = toml["e2e"][k]
    for p in firmware_parameters(cfg):
        expect[f"RAESS_CFG_{p.name}_ID"] = p.param_id
        expect[f"RAESS_CFG_{p.name}_MIN"] = p.raw_min
        expect[f"RAESS_CFG_{p.name}_MAX"] = p.raw_max
    bad = [f"{k}: header {defs.get(k)}, config {v}" for k, v in expect.items() if defs.get(k) != str(int(v))]
    lows = re.search(r"RAESS_CFG_TISSUE_EPS_LOW_RAW \{(.*)\}", text)
    want = [round(t["eps_low_n"] / 0.0001) for t in toml["tissue"]]
    if not lows or [int(x.strip().rstrip("L")) for x in lows.group(1).split(",")] != want:
        bad.append("RAESS_CFG_TISSUE_EPS_LOW_RAW differs from tissue[].eps_low_n")
    if bad:
        print("raess_config.h disagrees with the configuration:\n  " + "\n  ".join(bad), file=sys.stderr)
        return 1
    print(f"raess_config.h agrees with {args.config} ({len(expect) + 1} values)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
