"""A minimal host for end-to-end safety tests: heartbeat, clear the power-on stop, then keep the robot moving.

Run as its own process (so a test can SIGKILL it): ``python host_driver.py ENDPOINTS_JSON``. Prints
``moving`` once servoL motion has begun with the firmware's permit up.
"""

from __future__ import annotations

import json
import math
import sys
import time

from raess.bus import Link, open_bus
from raess.config import load_config
from raess.devices.robot import RobotClient
from raess.heartbeat import Heartbeat


def main() -> int:
    with open(sys.argv[1]) as f:
        ep = json.load(f)
    link = Link(open_bus(ep["firmware"]["bus"]), load_config())
    robot = RobotClient(ep["robot"]["host"])
    start = robot.read().tcp_pose.copy()
    t0 = time.monotonic()
    beats = Heartbeat(link)
    next_clear = 0.0
    announced = False
    k = 0
    while True:
        now = time.monotonic()
        beats.beat(now, "FOLLOWING")
        for _ in link.drain(0.004):
            pass
        st = link.latest("SafetyState")
        if st and st.signals["Latched"] and st.signals["Reason"] == "POWER_ON" and now >= next_clear:
            link.send_command("StopClearReq", ClearReason="POWER_ON")
            next_clear = now + 0.3
        if st and st.signals["State"] != "STOP" and st.signals["RunPermit"]:
            pose = start.copy()
            pose[0] += 0.005 * math.sin(2 * math.pi * 0.5 * (now - t0))  # +-5 mm at 0.5 Hz: ~16 mm/s peak
            robot.servo_l(pose, 0.008)
            if not announced and robot.read().speed_mm_s > 1.0:
                print("moving", flush=True)
                announced = True
        k += 1
        time.sleep(max(0.0, t0 + k * 0.008 - time.monotonic()))


if __name__ == "__main__":
    sys.exit(main())
