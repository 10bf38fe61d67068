"""``raess bench`` (``make bench``): benchmarks, each printed as a ratio against a named baseline measured
in the same run. Benchmarks measure; tests assert behaviour (developers' guide).
"""

from __future__ import annotations

import itertools
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from raess.bench_cycle import bench_cycle
from raess.bench_loop import bench_loop, bench_tracking_error
from raess.bench_reactions import bench_reactions


def _per_call(fn: Callable[[], object], min_time: float = 0.3) -> float:
    """Seconds per call (best of 5 runs of at least ``min_time``)."""
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= min_time / 5:
            break
        n *= 2
    best = dt / n
    for _ in range(4):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def bench_e2e() -> list[str]:
    from e2e.p11 import E2E_P11_DATAID_BOTH, e2e_p11_protect

    from raess import e2e

    buf = bytearray(range(8))
    ours = _per_call(lambda: e2e.protect(buf, 0x40, 3))
    ref = _per_call(lambda: e2e_p11_protect(buf, 0x40, data_id_mode=E2E_P11_DATAID_BOTH, increment_counter=False))
    return [f"e2e protect: raess.e2e {ours * 1e6:.2f} us vs autosar-e2e (C) {ref * 1e6:.2f} us: ratio {ours / ref:.1f}"]


def bench_codec() -> list[str]:
    from raess.codec import Codec

    codec = Codec()
    msg = codec.message("Force")
    values = {"Zone": 1, "Fx": 1.0, "Fy": -2.0, "Fz": 0.5, "Magnitude": 2.3}
    ours = _per_call(lambda: codec.encode("Force", values, 3))
    raw = {**values, "E2E_Crc": 0, "E2E_Counter": 0}
    ref = _per_call(lambda: msg.encode(raw, strict=True))
    return [
        f"codec encode (checked + E2E): {ours * 1e6:.1f} us vs cantools encode {ref * 1e6:.1f} us: "
        f"ratio {ours / ref:.2f}"
    ]


def bench_config_rtt(rounds: int = 50) -> list[str]:
    """Round trip host -> firmware -> host over the SLCAN pty: ConfigCmd pair to CmdAck."""
    from raess.bus import Link, Received, open_bus
    from raess.firmware import FirmwareProcess

    with tempfile.TemporaryDirectory() as tmp:
        fw = FirmwareProcess(Path(tmp))
        link = Link(open_bus(fw.spec()))
        rtts = []
        try:
            for _ in range(rounds):
                t0 = time.perf_counter()
                data, _ = link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=20)
                while time.perf_counter() - t0 < 1.0:
                    r = link.poll(0.001)
                    if (
                        isinstance(r, Received)
                        and r.name == "CmdAck"
                        and r.signals["AckedCounter"] == data.data[1] & 15
                    ):
                        rtts.append(time.perf_counter() - t0)
                        break
            period = 1e-3  # the firmware's tick: the floor any reply waits for
        finally:
            link.close()
            fw.stop()
    q = statistics.quantiles(rtts, n=100)
    return [
        f"config round trip over the pty ({len(rtts)}/{rounds}): p50 {q[49] * 1e3:.2f} ms, p99 {q[98] * 1e3:.2f} ms; "
        f"ratio p50 / firmware tick (1 ms): {q[49] / period:.1f}"
    ]


def _cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_rtde(seconds: float = 4.0) -> list[str]:
    """The UR5 simulator's RTDE output at 500 Hz (e-Series): arrival-period jitter at the real ur-rtde client,
    and the simulator's CPU use, against the ideal 2 ms period."""
    import rtde_receive
    from raess_sim.ur5.process import UR5SimProcess

    sim = UR5SimProcess("127.0.0.31", "5.11").start()
    try:
        pid = sim._proc.pid
        r = rtde_receive.RTDEReceiveInterface("127.0.0.31", 500.0)
        arrivals, last = [], r.getTimestamp()
        cpu0, t0 = _cpu_seconds(pid), time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            ts = r.getTimestamp()
            if ts != last:
                arrivals.append(time.perf_counter())
                last = ts
            time.sleep(0.0002)  # poll at 5 kHz without starving the client's receive thread
        cpu = (_cpu_seconds(pid) - cpu0) / (time.perf_counter() - t0)
        r.disconnect()
    finally:
        sim.stop()
    periods = [b - a for a, b in itertools.pairwise(arrivals)]
    q = statistics.quantiles(periods, n=100)
    ideal = 0.002
    return [
        f"RTDE 500 Hz at the client ({len(arrivals)} packets in {seconds:.0f} s = {len(arrivals) / seconds:.0f} Hz): "
        f"period p50 {q[49] * 1e3:.2f} ms, p99 {q[98] * 1e3:.2f} ms, max {max(periods) * 1e3:.2f} ms; "
        f"ratio p99 / ideal 2 ms: {q[98] / ideal:.2f}",
        f"UR5 simulator CPU at 500 Hz: {100 * cpu:.0f} % of one core",
    ]


def bench_planning() -> list[str]:
    """Paper 2's A* core against dijkstra3d and scikit-image on the InVesalius CT and its 512x512x343
    resampling (RAESS_BENCH_QUICK=1: the short form)."""
    from raess.planning.bench import main as planning_main

    return planning_main(quick=os.environ.get("RAESS_BENCH_QUICK") == "1")


def _firmware_bench(name: str) -> list[str]:
    import importlib.util

    from raess import paths

    script = paths.repo_root() / "firmware" / "tests" / "py" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, script)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.main()
    return list(out) if out else []


def bench_filter() -> list[str]:
    """The firmware's fixed-point adaptive Kalman step (native) against filterpy's step."""
    return _firmware_bench("bench_filter")


def bench_avr() -> list[str]:
    """ATmega328P budgets in simavr: flash, RAM, stack, cycles per tick and filter step, CPU % vs 50 %."""
    return _firmware_bench("bench_avr")


BENCHES: dict[str, Callable[[], list[str]]] = {
    "planning": bench_planning,
    "filter": bench_filter,
    "avr": bench_avr,
    "e2e": bench_e2e,
    "codec": bench_codec,
    "config-rtt": bench_config_rtt,
    "rtde": bench_rtde,
    "cycle": bench_cycle,  # the loop's own compute, without the OR around it (raess.bench_cycle)
    "loop": bench_loop,  # the loop's budgets, docs/control-loop.md (raess.bench_loop)
    "reactions": bench_reactions,  # end-to-end stop reaction times (raess.bench_reactions)
    "tracking-error": bench_tracking_error,
}


def main(names: list[str] | None = None) -> int:
    for name in names or list(BENCHES):
        print(f"== {name}", flush=True)
        for line in BENCHES[name]():
            print(f"   {line}", flush=True)
    return 0
