"""Dashboard server (TCP 29999): one command per line, one reply line each (UR "Dashboard Server" manuals,
CB-Series 3.x and e-Series 5.x).

The banner ``Connected: Universal Robots Dashboard Server`` is sent on connect; replies are the real
controller's strings. Unknown commands get ``could not understand: '<line>'``, as the controller does.
Lines longer than :data:`MAX_LINE` without a newline are answered the same way and dropped.
"""

from __future__ import annotations

from raess_sim.ur5 import states as st
from raess_sim.ur5.controller import URController
from raess_sim.ur5.net import Client, TcpServer, recv_some

DASHBOARD_PORT = 29999
BANNER = "Connected: Universal Robots Dashboard Server"
MAX_LINE = 4096


class DashboardServer:
    def __init__(
        self,
        ctrl: URController,
        host: str,
        port: int = DASHBOARD_PORT,
        *,
        serial_number: str = "2019300000",
        model: str = "UR5",
    ) -> None:
        self.ctrl = ctrl
        self.serial_number = serial_number
        self.model = model
        self.loaded_program = ""
        self.log: list[str] = []
        self._server = TcpServer(host, port, self._handle, "dashboard")

    def start(self) -> None:
        self._server.start()

    def stop(self) -> None:
        self._server.stop()

    @property
    def polyscope_version(self) -> str:
        v = self.ctrl.version
        date = "Feb 01 2023" if v[0] < 5 else "Jul 29 2021"
        return f"URSoftware {v[0]}.{v[1]}.{v[2]}.{v[3]} ({date})"

    def _handle(self, client: Client) -> None:
        client.send((BANNER + "\n").encode())
        buf = b""
        while True:
            data = recv_some(client, lambda: self._server.stopping)
            if data is None:
                return
            buf += data
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode("utf-8", errors="replace").strip("\r")
                reply, close = self.answer(line)
                client.send((reply + "\n").encode())
                if close:
                    client.close()
                    return
            if len(buf) > MAX_LINE:
                client.send(f"could not understand: '{buf[:64].decode('utf-8', errors='replace')}'\n".encode())
                buf = b""

    def answer(self, line: str) -> tuple[str, bool]:
        """The reply to one command line, and whether the server then closes the connection."""
        ctrl = self.ctrl
        cmd = line.strip()
        low = cmd.lower()
        self.log.append(cmd)
        if low == "quit":
            return "Disconnected", True
        if low == "polyscopeversion":
            return self.polyscope_version, False
        if low == "version":
            v = ctrl.version
            return f"{v[0]}.{v[1]}.{v[2]}.{v[3]}", False
        if low == "get serial number":
            return self.serial_number, False
        if low == "get robot model":
            return self.model, False
        if low == "is in remote control":
            return "true", False
        if low == "robotmode":
            return f"Robotmode: {st.RobotMode(ctrl.robot_mode).name}", False
        if low == "safetymode":
            return f"Safetymode: {ctrl.safety_mode.name}", False
        if low == "safetystatus":
            return f"Safetystatus: {ctrl.safety_mode.name}", False
        if low == "running":
            return f"Program running: {'true' if ctrl.program_running else 'false'}", False
        if low == "programstate":
            name = self.loaded_program or "<unnamed>"
            return f"{'PLAYING' if ctrl.program_running else 'STOPPED'} {name}", False
        if low == "get loaded program":
            return (f"Loaded program: {self.loaded_program}" if self.loaded_program else "No program loaded"), False
        if low.startswith("load "):
            return f"File not found: {cmd[5:]}", False
        if low == "stop":
            if ctrl.program_running:
                ctrl.stop_program("dashboard stop")
                return "Stopped", False
            return "Failed to execute: stop", False
        if low == "pause":
            return ("Pausing program" if ctrl.program_running else "Failed to execute: pause"), False
        if low == "play":
            return ("Starting program" if self.loaded_program else "Failed to execute: play"), False
        if low == "power on":
            return ctrl.power_on(), False
        if low == "power off":
            return ctrl.power_off(), False
        if low == "brake release":
            return ctrl.brake_release(), False
        if low == "unlock protective stop":
            return ctrl.unlock_protective_stop(), False
        if low == "close safety popup":
            return "closing safety popup", False
        if low == "close popup":
            return "closing popup", False
        if low.startswith("popup "):
            return "showing popup", False
        if low.startswith("addtolog "):
            return "Added log message", False
        if low == "isprogramsaved":
            return f"true {self.loaded_program}".rstrip(), False
        if low == "restart safety":
            return "Restarting safety", False
        if low == "shutdown":
            return "Shutting down", False
        if low == "clear operational mode":
            return "No longer controlling the operational mode. Current operational mode: 'automatic'.", False
        return f"could not understand: '{cmd}'", False
