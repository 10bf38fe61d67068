"""Device keys, the production-build key rules, and authenticated commands from the host's Link."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from raess import secoc
from raess.bus import Link, open_bus
from raess.config import load_config
from raess.paths import repo_root

GEN_KEY = repo_root() / "firmware" / "tools" / "gen_key_header.py"


def gen_key(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(repo_root() / "host")}
    return subprocess.run([sys.executable, str(GEN_KEY), *args], capture_output=True, text=True, env=env, timeout=60)


def test_a_new_key_is_private_random_and_never_overwritten(tmp_path: Path) -> None:
    a = secoc.write_key(tmp_path / "a.key")
    b = secoc.write_key(tmp_path / "b.key")
    assert a.key != b.key and len(a.key) == 16 and not a.development
    assert secoc.key_is_private(a.path)
    assert a.key.hex() not in repr(a)  # the secret is never printed
    with pytest.raises(secoc.KeyFileError, match="never overwritten"):
        secoc.write_key(tmp_path / "a.key")
    assert secoc.read_key(tmp_path / "a.key").key == a.key
    (tmp_path / "file").write_text("")
    with pytest.raises(secoc.KeyFileError, match="cannot create the key file's folder"):
        secoc.write_key(tmp_path / "file" / "b.key")  # a parent that is a file


@pytest.mark.parametrize(
    ("text", "problem"),
    [("", "found 0 lines"), ("zz" * 16, "not hexadecimal"), ("00" * 8, "SipHash-2-4 needs 16"), ("00\n11", "2 lines")],
)
def test_bad_key_files_name_the_problem(tmp_path: Path, text: str, problem: str) -> None:
    p = tmp_path / "k.key"
    p.write_text(text)
    with pytest.raises(secoc.KeyFileError, match=problem) as e:
        secoc.read_key(p)
    assert str(p) in str(e.value)
    with pytest.raises(secoc.KeyFileError, match="no such key file"):
        secoc.read_key(tmp_path / "missing.key")


def test_a_development_build_makes_its_own_key(tmp_path: Path) -> None:
    key, header = tmp_path / "dev.key", tmp_path / "raess_key.h"
    r = gen_key("--key-file", str(key), "-o", str(header))
    assert r.returncode == 0, r.stderr
    dk = secoc.read_key(key)
    assert dk.development and secoc.key_is_private(key)
    text = header.read_text()
    assert "KEY_KIND_DEVELOPMENT" in text and f"0x{dk.key[0]:02X}u" in text


def test_a_production_build_refuses_missing_development_and_readable_keys(tmp_path: Path) -> None:
    header = tmp_path / "raess_key.h"
    r = gen_key("--key-file", str(tmp_path / "none.key"), "-o", str(header), "--production")
    assert r.returncode == 1 and "no such key file" in r.stderr and not header.exists()
    dev = secoc.write_key(tmp_path / "dev.key", development=True)
    r = gen_key("--key-file", str(dev.path), "-o", str(header), "--production")
    assert r.returncode == 1 and "development key" in r.stderr and not header.exists()
    unit = secoc.write_key(tmp_path / "unit-0042.key")
    unit.path.chmod(0o644)
    r = gen_key("--key-file", str(unit.path), "-o", str(header), "--production")
    assert r.returncode == 1 and "chmod 600" in r.stderr and not header.exists()
    unit.path.chmod(0o600)
    r = gen_key("--key-file", str(unit.path), "-o", str(header), "--production")
    assert r.returncode == 0, r.stderr
    assert "KEY_KIND_PROVISIONED" in header.read_text()


def test_link_commands_carry_the_mac_and_follow_the_firmware_floor() -> None:
    cfg = load_config()
    key = secoc.DeviceKey(bytes(range(16)), True, Path("test.key"))
    fw = Link(open_bus("virtual:secoc"), cfg, node="FW")
    host = Link(open_bus("virtual:secoc"), cfg, key=key)
    try:
        fw.send("AuthStatus", KeyKind=1, FreshnessFloor=5000, AuthRejects=0)
        while (rec := host.poll(0.5)) is not None and getattr(rec, "name", "") != "AuthStatus":
            pass
        data, auth = host.send_command("ModeCmd", Mode=1)
        got = fw.codec.db.decode_message(auth.arbitration_id, auth.data)
        assert got["FreshnessLow"] == 5001 and got["DataCounter"] == data.data[1] & 0x0F
        assert got["Mac"] == secoc.mac(key.key, data.arbitration_id, bytes(data.data), 5001)
        _, auth2 = host.send_command("ModeCmd", Mode=1)
        assert fw.codec.db.decode_message(auth2.arbitration_id, auth2.data)["FreshnessLow"] == 5002
    finally:
        fw.close()
        host.close()
