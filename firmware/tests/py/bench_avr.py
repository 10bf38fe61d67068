"""AVR budget measurement: flash / static RAM (avr-size), and, on the emulated UNO (simavr board runner in
lockstep, 16 MHz), stack high-water mark, cycles per tick and per Kalman step, and the CPU share of the
1 kHz tick + six filtered axes at 200 Hz, each with its ratio to the budget.

Workload: 2000 ticks of a moving IMU (the sines of hil_tests/test_avr_board.py), force at rest, pedals
released, host heartbeat at 50 Hz over the SLCAN pty. ``main()`` returns the report lines.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
ELF = ROOT / "firmware" / "build" / "avr" / "raess-fw.elf"
RUNNER = ROOT / "sim" / "avr_board" / "build" / "raess-avr-board"
sys.path[:0] = [str(ROOT / "host"), str(ROOT / "sim")]

F_CPU = 16_000_000
FLASH_MAX, RAM_MAX, SRAM = 16384, 1024, 2048  # budgets (firmware/Makefile) and the ATmega328P's SRAM
CPU_BUDGET_PCT = 50.0
TICK_CYCLES = F_CPU // 1000
TICKS = 2000
# half SipRounds per MAC, from the firmware's own header
SECOC_JOB_STEPS = int(re.search(r"#define SECOC_JOB_STEPS (\d+)u", (ROOT / "firmware/src/secoc.h").read_text())[1])


def _imu_regs(tick: int) -> bytes:
    vals = []
    for axis in range(7):
        amp = 0 if axis == 3 else (800 if axis < 3 else 300)
        base = 8192 if axis == 2 else 0
        noise = ((tick * 7919 + axis * 104729) % 61) - 30
        vals.append(int(base + amp * math.sin(2 * math.pi * tick / (400 + 37 * axis)) + noise))
    return struct.pack(">7h", *vals)


def sizes() -> tuple[int, int]:
    out = subprocess.run(["avr-size", str(ELF)], check=True, capture_output=True, text=True).stdout
    text, data, bss = (int(v) for v in out.splitlines()[1].split()[:3])
    return text + data, data + bss


def run_board(ticks: int = TICKS) -> dict:
    from raess.bus import Link, open_bus
    from raess.config import load_config
    from raess.firmware import FirmwareProcess
    from raess_sim.simio import Inputs, SimIoServer

    cfg = load_config()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        report = tmp / "cycles.json"
        wrapper = tmp / "board.sh"  # FirmwareProcess builds the command line; add --report-cycles
        wrapper.write_text(f'#!/bin/sh\nexec "{RUNNER}" --report-cycles "{report}" "$@"\n')
        wrapper.chmod(0o755)
        server = SimIoServer(str(tmp / "simio.sock"))
        fw = FirmwareProcess(tmp, sim_io=server.path, lockstep=True, binary=wrapper)
        link = None
        try:
            server.accept(5.0)
            link = Link(open_bus(fw.spec(cfg["bus"]["serial_baud"], cfg["bus"]["can_bitrate"])), cfg)
            for tick in range(1, ticks + 1):
                if tick % 20 == 0:
                    link.send("HostHeartbeat", HostState="READY", HostUptimeMs=tick)
                if tick % 100 == 50:  # an authenticated command every 100 ms: its MAC is verified on the UNO
                    link.send_command("ConfigCmd", ParamId="PEDAL_DEBOUNCE_MS", PedalDebounceMs=20)
                server.send_inputs(Inputs(tick_ms=tick, imu_regs=_imu_regs(tick)))
                server.step(tick, timeout=5.0)
                while link.poll(0.0) is not None:
                    pass
        finally:
            if link is not None:
                link.close()
            fw.stop()
            server.close()
        return json.loads(report.read_text())


def _line(name: str, value: float, unit: str, budget: float | None, fmt: str = ".0f") -> str:
    head = f"{name:<40} {value:>10{fmt}} {unit:<7}"
    return head if budget is None else f"{head} budget {budget:>8{fmt}}  ratio {value / budget:5.2f}"


def main() -> list[str]:
    flash, ram = sizes()
    rep = run_board()
    lp, flt, imu, mac = rep["loop"], rep["filter"], rep["imu_read"], rep["mac"]
    stack_room = SRAM - ram
    per_tick = lp["wall"] / lp["n"]
    per_step = flt["active"] / flt["n"]  # a FILTER segment is one axis step
    lines = [
        f"AVR image {ELF.relative_to(ROOT)}, emulated ATmega328P at 16 MHz, {lp['n']} ticks "
        f"(IMU motion, host heartbeat 50 Hz, a command each 100 ms, lockstep)",
        _line("flash (text + data)", flash, "bytes", FLASH_MAX),
        _line("static RAM (data + bss)", ram, "bytes", RAM_MAX),
        _line("stack high-water mark", rep["stack_bytes"], "bytes", stack_room),
        _line("cycles per tick, mean (loop wall)", per_tick, "cycles", TICK_CYCLES),
        _line("cycles per tick, max", lp["max_wall"], "cycles", TICK_CYCLES),
        _line("cycles per Kalman step (one axis), mean", per_step, "cycles", None),
        _line("IMU read (14 bytes I2C), mean wall", imu["wall"] / max(imu["n"], 1), "cycles", None),
        _line("IMU read, CPU awake part", imu["active"] / max(imu["n"], 1), "cycles", None),
        _line("MAC, one tick's half SipRound, mean", mac["active"] / max(mac["n"], 1), "cycles", TICK_CYCLES),
        _line(
            "MAC, whole (SipHash-2-4 of 14 bytes)",
            SECOC_JOB_STEPS * mac["active"] / max(mac["n"], 1),
            "cycles",
            TICK_CYCLES,
        ),
        f"{'MAC half rounds measured':<40} {mac['n']:>10}",
        _line("CPU: 1 kHz tick + 6 axes at 200 Hz", rep["loop_wall_pct"], "%", CPU_BUDGET_PCT, ".1f"),
        _line("CPU: of which Kalman (6 axes at 200 Hz)", 100 * flt["active"] / rep["cycles"], "%", None, ".1f"),
        _line("CPU: all awake time (incl. ISRs)", rep["cpu_busy_pct"], "%", None, ".1f"),
        f"{'loop() runs ending after the next tick':<40} {rep['loop_late']:>10} of {lp['n']}",
        f"{'skipped ticks':<40} {rep['loop_overruns']:>10}",
    ]
    return lines


if __name__ == "__main__":
    if not (ELF.exists() and RUNNER.exists()):
        sys.exit(f"build first: make -C firmware avr ({ELF}, {RUNNER})")
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    print("\n".join(main()))
