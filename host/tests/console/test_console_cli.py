"""``raess console`` arguments: the socket is required (flag or environment), a bad config is exit 2."""

from __future__ import annotations

import argparse

import pytest
from raess.console import cli

pytestmark = pytest.mark.timeout(30)


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.add_arguments(parser)
    return parser.parse_args(argv)


def test_socket_from_flag_or_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RAESS_OPERATOR_SOCKET", "/run/env.sock")
    monkeypatch.delenv("RAESS_WORLD_CONTROL", raising=False)
    assert parse([]).socket == "/run/env.sock"
    args = parse(["--socket", "/run/a.sock", "--world-control", "/run/w.sock"])
    assert (args.socket, args.world_control) == ("/run/a.sock", "/run/w.sock")


def test_no_socket_or_a_bad_config_is_exit_2(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("RAESS_OPERATOR_SOCKET", raising=False)
    assert cli.run(parse([])) == 2
    assert "no operator socket" in capsys.readouterr().err
    assert cli.run(parse(["--socket", "/run/a.sock", "--config", "/no/such/raess.toml"])) == 2
    assert "cannot read" in capsys.readouterr().err
