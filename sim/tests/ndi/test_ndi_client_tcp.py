"""Polaris Vega over TCP, driven by the real scikit-surgerynditracker ``vega`` client."""

from __future__ import annotations

import pytest
from raess_sim.ndi import NDISim, TcpTransport
from test_ndi_client_pty import assert_tracks

from conftest import loopback


def vega(address: tuple[str, int], roms: list[str]) -> dict[str, object]:
    return {"tracker type": "vega", "ip address": address[0], "port": address[1], "romfiles": roms}


@pytest.mark.timeout(60)
def test_vega_over_tcp_default_tx(tcp_server, run_client, roms) -> None:
    sim, server = tcp_server()
    result = run_client(vega(server.address, roms), frames=20, period=0.03)
    assert result["capture"] == "TX:0801"  # default firmware " Polaris Vega 008" is in the TX list
    assert_tracks(sim, result, 3)


@pytest.mark.timeout(60)
def test_vega_over_tcp_bx(tcp_server, run_client, roms) -> None:
    sim, server = tcp_server(firmware="Polaris Vega 009")
    result = run_client(vega(server.address, roms[:2]), frames=20, period=0.03)
    assert result["capture"] == "BX:0801"
    assert_tracks(sim, result, 2)


@pytest.mark.timeout(60)
def test_tcp_serves_successive_clients(tcp_server, run_client, roms) -> None:
    sim, server = tcp_server()
    for _ in range(2):
        assert_tracks(sim, run_client(vega(server.address, roms), frames=3), 3)


@pytest.mark.timeout(60)
def test_cli_tcp(cli_server, run_client, roms) -> None:
    _, line = cli_server("--tcp", f"{loopback()}:0")
    host, port = line.removeprefix("ndi tcp: ").rsplit(":", 1)
    result = run_client(vega((host, int(port)), roms), frames=10)
    assert_tracks(NDISim(model="vega"), result, 3)


@pytest.mark.timeout(10)
@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.1", "::"])
def test_tcp_binds_loopback_only(host: str) -> None:
    with pytest.raises(ValueError, match="loopback"):
        TcpTransport(NDISim(), host, 0)
