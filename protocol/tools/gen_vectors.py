#!/usr/bin/env python3
"""Generate the shared test vectors in protocol/vectors/ from protocol/raess.dbc.

The C tests (firmware/tests) and the Python tests (protocol/tests) both check every vector byte for
byte. The files are committed; ``--check`` fails if they differ from what the DBC gives now (run by
``make test``), so a catalogue change cannot silently leave stale vectors behind.

* ``frames.json``: per message, raw signal values (integers exactly as the generated C struct holds them)
  and the 8 protected bytes; raw values sit on the raw grid, so C (``--use-round``) and Python agree.
* ``e2e.json``: CRC-8 P11 cases (incl. the check values 0x123 -> 0xCC / 0x91) and receiver sequences with
  the expected status and state-machine state after each frame.
* ``slcan.json``: valid SLCAN lines with their frames, and invalid lines that must be rejected.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import random
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import catalogue
from raess import e2e
from raess.config import load_config
from raess.protocol import E2E_COUNTER, E2E_CRC, load_dbc

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "protocol"


def raw_range(sig) -> tuple[int, int]:
    lo_bits = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi_bits = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    lo = lo_bits if sig.minimum is None else math.ceil((sig.minimum - sig.offset) / sig.scale - 1e-9)
    hi = hi_bits if sig.maximum is None else math.floor((sig.maximum - sig.offset) / sig.scale + 1e-9)
    return max(lo, lo_bits), min(hi, hi_bits)


def frame_vectors(rng: random.Random) -> list[dict]:
    db = load_dbc()
    out = []
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        mux = next((s for s in msg.signals if s.is_multiplexer), None)
        selectors = sorted({i for s in msg.signals for i in (s.multiplexer_ids or [])}) if mux else [None]
        for sel in selectors:
            for kind in ("min", "max", "rand", "rand"):
                raw: dict[str, int] = {}
                for sig in msg.signals:
                    if sig.name in (E2E_CRC, E2E_COUNTER):
                        continue
                    if sig.multiplexer_ids and sel not in sig.multiplexer_ids:
                        continue
                    if sig is mux:
                        raw[sig.name] = sel
                        continue
                    lo, hi = raw_range(sig)
                    raw[sig.name] = lo if kind == "min" else hi if kind == "max" else rng.randint(lo, hi)
                counter = {"min": 0, "max": 14}.get(kind, rng.randint(0, 14))
                data = bytearray(msg.encode({**raw, E2E_CRC: 0, E2E_COUNTER: 0}, scaling=False, strict=False))
                e2e.protect(data, msg.frame_id, counter)
                raw[E2E_CRC] = data[0]
                raw[E2E_COUNTER] = counter
                out.append(
                    {"message": msg.name, "id": msg.frame_id, "raw": dict(sorted(raw.items())), "data": data.hex()}
                )
    return out


def e2e_vectors(rng: random.Random) -> dict:
    crc = [
        {"data_id": 0x123, "data": "00" * 8, "crc": 0xCC},
        {"data_id": 0x123, "data": "0001" + "00" * 6, "crc": 0x91},
    ]
    ids = [m.frame_id for m in load_dbc().messages]
    for _ in range(40):
        data = bytearray(rng.randbytes(8))
        did = rng.choice(ids)
        crc.append({"data_id": did, "data": data.hex(), "crc": e2e.crc8_p11(did, data)})
    for c in crc:
        assert c["crc"] == e2e.crc8_p11(c["data_id"], bytes.fromhex(c["data"]))
    cfg = load_config()["e2e"]
    sm_args = {k: cfg[k] for k in ("window_size", "min_ok_init", "min_ok_invalid", "max_error_valid")}
    scripted = [
        (0, True),
        (1, True),
        (1, True),
        (2, True),
        (5, True),
        (9, True),
        (10, True),
        (11, False),
        (12, True),
        (13, True),
        (14, True),
        (0, True),
        (15, True),
        (1, True),
        (1, False),
        (3, True),
        (4, True),
        (8, True),
        (12, True),
        (14, True),
        (2, True),
        (3, True),
        (4, True),
        (5, True),
    ]
    sequences = []
    for steps_in in [scripted] + [
        [(rng.randint(0, 15), rng.random() > 0.15) for _ in range(rng.randint(5, 40))] for _ in range(12)
    ]:
        ck, sm = e2e.Checker(0x40, 8, cfg["max_delta_counter"]), e2e.StateMachine(**sm_args)
        steps = []
        for counter, ok in steps_in:
            data = bytearray(8)
            data[1] = counter
            data[0] = e2e.crc8_p11(0x40, data) ^ (0 if ok else 0x5A)
            status = ck.check(data)
            state = sm.feed(status)
            steps.append({"counter": counter, "crc_ok": ok, "expect": status.value, "state": state.value})
        sequences.append({"data_id": 0x40, "max_delta": cfg["max_delta_counter"], "steps": steps})
    return {"state_machine": sm_args, "crc": crc, "sequences": sequences}


def slcan_vectors(frames: list[dict], rng: random.Random) -> dict:
    valid = []
    for f in frames[::3]:
        data = bytes.fromhex(f["data"])
        valid.append(
            {
                "line": f"t{f['id']:03X}{len(data)}{data.hex().upper()}\r",
                "id": f["id"],
                "extended": False,
                "data": data.hex(),
            }
        )
    for _ in range(6):
        ident = rng.randint(0, 0x1FFFFFFF)
        data = rng.randbytes(rng.randint(0, 8))
        valid.append(
            {"line": f"T{ident:08X}{len(data)}{data.hex()}\r", "id": ident, "extended": True, "data": data.hex()}
        )
    valid.append({"line": "t7FF0\r", "id": 0x7FF, "extended": False, "data": ""})
    valid.append({"line": "t0102abcd\x07", "id": 0x010, "extended": False, "data": "abcd"})
    invalid = [
        "t12\r",
        "t1234\r",
        "tZZZ0\r",
        "t0409" + "00" * 9 + "\r",
        "t80000\r",
        "T200000000\r",
        "t0102ab\r",
        "t0102abcdef\r",
        "t01020g0h\r",
        "T1234567\r",
        "x0100\r",
        "t010\r",
        "t0108" + "0" * 15 + "\r",
    ]
    return {"valid": valid, "invalid": invalid}


def readme_with_table() -> str:
    """protocol/README.md with its generated catalogue section replaced."""
    readme = (ROOT / "protocol" / "README.md").read_text()
    begin = readme.index("<!-- catalogue:begin")
    begin = readme.index("\n", begin) + 1
    end = readme.index("<!-- catalogue:end -->")
    return readme[:begin] + catalogue.markdown() + readme[end:]


def build() -> dict[str, str]:
    rng = random.Random(20181026)  # fixed seed: the vectors are deterministic
    frames = frame_vectors(rng)
    dbc_sha = hashlib.sha256((ROOT / "protocol" / "raess.dbc").read_bytes()).hexdigest()
    files = {
        "frames.json": {"dbc_sha256": dbc_sha, "frames": frames},
        "e2e.json": e2e_vectors(rng),
        "slcan.json": slcan_vectors(frames, rng),
    }
    out = {f"vectors/{name}": json.dumps(body, indent=1) + "\n" for name, body in files.items()}
    out["README.md"] = readme_with_table()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if the committed vectors are out of date")
    args = ap.parse_args()
    files = build()
    if args.check:
        stale = [n for n, text in files.items() if not (OUT / n).exists() or (OUT / n).read_text() != text]
        if stale:
            print(f"protocol/: out of date: {stale}; run `make vectors` and commit", file=sys.stderr)
            return 1
        print(f"protocol/: up to date ({', '.join(files)})")
        return 0
    (OUT / "vectors").mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (OUT / name).write_text(text)
    print(f"wrote {', '.join(str(OUT / n) for n in files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
