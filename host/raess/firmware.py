"""The native firmware (``firmware/build/native/raess-fw``) as a child process of the host or a test."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import time
from pathlib import Path

from raess import paths
from raess.realtime import unprivileged_children

FIRMWARE_PRIORITY = 30  # above the world (25) and the host loop (20): the safety layer runs first


class FirmwareError(RuntimeError):
    """The firmware could not be started, or ended unexpectedly."""


class FirmwareProcess:
    """Start ``raess-fw`` on a pty (SLCAN) and/or a SocketCAN interface, optionally on the sim-I/O socket.

    ``spec()`` gives the host's bus spec for the pty; the process is stopped with SIGTERM on ``stop()``.
    """

    def __init__(
        self,
        run_dir: Path,
        *,
        pty: bool = True,
        can: str | None = None,
        sim_io: str | None = None,
        lockstep: bool = False,
        binary: Path | None = None,
        timeout: float = 5.0,
        target: str = "native",
        nv: Path | None = None,
    ) -> None:
        """``target``: "native" (the Linux process) or "avr" (the ATmega328P image in the simavr board runner,
        which speaks the same CLI and the serial link only). ``nv``: the EEPROM's file (default
        ``run_dir/fw-nv.bin``; the simavr board loads it into the emulated EEPROM and writes it back): a
        firmware restarted on the same file keeps its authentication freshness floor, as a real UNO keeps
        its EEPROM."""
        if target == "avr":
            self.binary = binary or paths.repo_root() / "sim" / "avr_board" / "build" / "raess-avr-board"
            elf = paths.repo_root() / "firmware" / "build" / "avr" / "raess-fw.elf"
            if not elf.exists():
                raise FirmwareError(f"{elf} is not built: run `make -C firmware avr`")
            if can:
                raise FirmwareError("the UNO has no CAN controller: the AVR image speaks the serial link only")
            cmd_head = [str(self.binary), "--elf", str(elf), "--nv", str(nv or run_dir / "fw-nv.bin")]
        elif target == "native":
            self.binary = binary or paths.firmware_binary()
            cmd_head = [str(self.binary)]
            if self.binary.name == paths.firmware_binary().name:  # not the simavr board runner's CLI
                cmd_head += ["--nv", str(nv or run_dir / "fw-nv.bin")]
        else:
            raise FirmwareError(f"firmware target {target!r}: 'native' or 'avr'")
        if not self.binary.exists():
            raise FirmwareError(f"{self.binary} is not built: run `make -C firmware {target}`")
        cmd = cmd_head
        self.link_path = run_dir / "fw.pty" if pty else None
        if self.link_path:
            cmd += ["--pty-link", str(self.link_path)]
        if can:
            cmd += ["--can", can]
        if sim_io:
            cmd += ["--sim-io", sim_io]
        if lockstep:
            cmd += ["--lockstep"]
        self.cmd = cmd
        with unprivileged_children():  # its priority is set below, on purpose, not inherited
            self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.scheduling = self._realtime(FIRMWARE_PRIORITY)
        self.pty: str | None = None
        if pty:
            line = self._read_line(timeout)
            if not line.startswith("slcan pty: "):
                self.stop()
                raise FirmwareError(f"{' '.join(cmd)}: expected 'slcan pty: ...', got {line!r}")
            self.pty = line.removeprefix("slcan pty: ").strip()
        else:
            time.sleep(0.1)
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode() if self.proc.stderr else ""
                raise FirmwareError(f"{' '.join(cmd)} exited with {self.proc.returncode}: {err.strip()}")

    def _realtime(self, priority: int) -> str:
        """On hardware the firmware owns its MCU; as a Linux process it gets SCHED_FIFO where permitted."""
        try:
            os.sched_setscheduler(self.proc.pid, os.SCHED_FIFO, os.sched_param(priority))
        except (PermissionError, OSError, AttributeError) as exc:
            return f"normal scheduling ({exc})"
        return f"SCHED_FIFO priority {priority}"

    def _read_line(self, timeout: float) -> str:
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout
        buf = b""
        while not buf.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self.proc.stdout], [], [], left)[0]:
                return buf.decode(errors="replace")
            chunk = os.read(self.proc.stdout.fileno(), 1)
            if not chunk:
                return buf.decode(errors="replace")
            buf += chunk
        return buf.decode(errors="replace")

    def spec(self, baud: int = 500000, bitrate: int = 500000) -> str:
        if self.pty is None:
            raise FirmwareError("firmware was started without a pty")
        return f"slcan:{self.pty}?baud={baud}&bitrate={bitrate}"

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for f in (self.proc.stdout, self.proc.stderr):
            if f:
                f.close()
        return self.proc.returncode

    def kill(self) -> None:
        """SIGKILL: the firmware dies without cleaning up (fault injection)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
