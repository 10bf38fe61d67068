"""Stand-ins for ur-rtde's RTDEControlInterface, built inside the robot command process (pickled by name)."""

from __future__ import annotations

import os
import time


class RecordingControl:
    """Every command takes ``delay_s`` (ur-rtde's spin until the controller is ready), then returns what ran and
    on which scheduler; ``fail`` names a command that raises as ur-rtde does when its script is gone."""

    def __init__(self, host: str, delay_s: float = 0.0, fail: str | None = None) -> None:
        self.host, self.delay_s, self.fail = host, delay_s, fail

    def _run(self, name: str, *args: object) -> tuple:
        time.sleep(self.delay_s)
        if name == self.fail:
            raise RuntimeError("RTDE control script is not running")
        return name, args, os.sched_getscheduler(0)

    def servoL(self, *args: object) -> tuple:  # ur-rtde's names
        return self._run("servoL", *args)

    def servoStop(self, *args: object) -> tuple:
        return self._run("servoStop", *args)

    def stopScript(self) -> None:
        pass

    def disconnect(self) -> None:
        pass


class CutControl(RecordingControl):
    """The first one built (no file at ``marker`` yet) has a cut connection: every command returns False, as
    ur-rtde's do once its script stopped. The ones built after it (a restarted process) work."""

    def __init__(self, host: str, marker: str) -> None:
        super().__init__(host)
        self.cut = not os.path.exists(marker)
        open(marker, "a").close()

    def _run(self, name: str, *args: object) -> tuple | bool:
        return False if self.cut else super()._run(name, *args)


def refusing_control(host: str) -> RecordingControl:
    raise RuntimeError(f"could not connect to the controller at {host}")
