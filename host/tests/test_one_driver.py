"""One driver of the robot: outside the device clients (raess.devices) only the control loop's command stage
(raess.control.loop) sends a robot command. Everything else that wants motion installs a motion source or a
policy in the running loop, so every command goes through its one safety precedence."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(60)

PACKAGE = Path(__file__).resolve().parents[1] / "raess"
ROBOT_COMMANDS = {"servo_l", "hold", "servoL", "servoStop", "stopL", "stopJ", "speedL", "speedJ", "speedStop",
                  "moveL", "moveJ", "servoJ", "servoC", "stop_linear", "move_to_pose"}  # fmt: skip
ALLOWED = {"control/loop.py"}


def robot_command_calls(tree: ast.AST) -> list[tuple[int, str]]:
    calls = (n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute))
    return [(n.lineno, n.func.attr) for n in calls if n.func.attr in ROBOT_COMMANDS]


def test_only_the_loop_and_the_device_clients_command_the_robot() -> None:
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith("devices/") or rel in ALLOWED:
            continue
        offenders += [f"{rel}:{line} .{name}()" for line, name in robot_command_calls(ast.parse(path.read_text()))]
    assert not offenders, "robot commands outside the control loop: " + ", ".join(offenders)


def test_the_check_finds_a_robot_command() -> None:
    assert robot_command_calls(ast.parse("def f(r):\n    r.robot.servo_l(p, 0.008)\n")) == [(2, "servo_l")]
