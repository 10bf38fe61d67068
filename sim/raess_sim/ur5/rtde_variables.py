"""The RTDE variable catalogue: output (controller -> client) and input (client -> controller) fields.

Names and types from UR's RTDE Guide ("Robot Controller Outputs" / "Robot Controller Inputs" tables).
Only a few fields depend on the software generation; those carry the first version that has them (CB3 3.x,
e-Series 5.x; ``None`` = not on that generation). An unknown or unavailable name is answered ``NOT_FOUND``.
"""

from __future__ import annotations

from dataclasses import dataclass

Version = tuple[int, int]


@dataclass(frozen=True)
class Variable:
    name: str
    type: str
    cb3: Version | None = (3, 0)
    eseries: Version | None = (5, 0)

    def available(self, version: Version) -> bool:
        first = self.cb3 if version[0] < 5 else self.eseries
        return first is not None and version >= first


def _v(name: str, typ: str, cb3: Version | None = (3, 0), e: Version | None = (5, 0)) -> Variable:
    return Variable(name, typ, cb3, e)


_OUTPUTS: list[Variable] = [
    _v("timestamp", "DOUBLE"),
    *[
        _v(n, "VECTOR6D")
        for n in (
            "target_q",
            "target_qd",
            "target_qdd",
            "target_current",
            "target_moment",
            "actual_q",
            "actual_qd",
            "actual_current",
            "joint_control_output",
            "actual_TCP_pose",
            "actual_TCP_speed",
            "actual_TCP_force",
            "target_TCP_pose",
            "target_TCP_speed",
            "joint_temperatures",
            "actual_joint_voltage",
        )
    ],
    _v("actual_current_window", "VECTOR6D", None, (5, 12)),
    _v("actual_current_as_torque", "VECTOR6D", None, (5, 23)),
    _v("actual_digital_input_bits", "UINT64"),
    _v("actual_digital_output_bits", "UINT64"),
    _v("actual_execution_time", "DOUBLE"),
    _v("robot_mode", "INT32"),
    _v("joint_mode", "VECTOR6INT32"),
    _v("safety_mode", "INT32"),
    _v("safety_status", "INT32", (3, 10), (5, 4)),
    _v("actual_tool_accelerometer", "VECTOR3D"),
    _v("speed_scaling", "DOUBLE"),
    _v("target_speed_fraction", "DOUBLE"),
    _v("actual_momentum", "DOUBLE"),
    _v("actual_main_voltage", "DOUBLE"),
    _v("actual_robot_voltage", "DOUBLE"),
    _v("actual_robot_current", "DOUBLE"),
    _v("runtime_state", "UINT32"),
    _v("elbow_position", "VECTOR3D", (3, 5)),
    _v("elbow_velocity", "VECTOR3D", (3, 5)),
    _v("robot_status_bits", "UINT32"),
    _v("safety_status_bits", "UINT32"),
    _v("analog_io_types", "UINT32"),
    _v("standard_analog_input0", "DOUBLE"),
    _v("standard_analog_input1", "DOUBLE"),
    _v("standard_analog_output0", "DOUBLE"),
    _v("standard_analog_output1", "DOUBLE"),
    _v("io_current", "DOUBLE"),
    _v("euromap67_input_bits", "UINT32"),
    _v("euromap67_output_bits", "UINT32"),
    _v("euromap67_24V_voltage", "DOUBLE"),
    _v("euromap67_24V_current", "DOUBLE"),
    _v("tool_mode", "UINT32"),
    _v("tool_analog_input_types", "UINT32"),
    _v("tool_analog_input0", "DOUBLE"),
    _v("tool_analog_input1", "DOUBLE"),
    _v("tool_output_voltage", "INT32"),
    _v("tool_output_current", "DOUBLE"),
    _v("tool_temperature", "DOUBLE"),
    _v("tcp_force_scalar", "DOUBLE"),
    _v("output_bit_registers0_to_31", "UINT32"),
    _v("output_bit_registers32_to_63", "UINT32"),
    _v("input_bit_registers0_to_31", "UINT32"),
    _v("input_bit_registers32_to_63", "UINT32"),
    _v("tool_output_mode", "UINT8", None, (5, 2)),
    _v("tool_digital_output0_mode", "UINT8", None, (5, 2)),
    _v("tool_digital_output1_mode", "UINT8", None, (5, 2)),
    _v("payload", "DOUBLE", (3, 11), (5, 5)),
    _v("payload_cog", "VECTOR3D", (3, 11), (5, 5)),
    _v("payload_inertia", "VECTOR6D", (3, 15), (5, 5)),
    _v("script_control_line", "UINT32", (3, 14), (5, 9)),
    _v("ft_raw_wrench", "VECTOR6D", None, (5, 9)),
    _v("joint_position_deviation_ratio", "DOUBLE", None, (5, 9)),
    _v("collision_detection_ratio", "DOUBLE", None, (5, 9)),
    _v("time_scale_source", "UINT32", None, (5, 9)),
    *[_v(f"output_bit_register_{i}", "BOOL", (3, 9), (5, 3)) for i in range(64, 128)],
    *[_v(f"input_bit_register_{i}", "BOOL", (3, 9), (5, 3)) for i in range(64, 128)],
    *[
        _v(f"output_int_register_{i}", "INT32", (3, 0) if i < 24 else (3, 9), (5, 0) if i < 24 else (5, 3))
        for i in range(48)
    ],
    *[
        _v(f"input_int_register_{i}", "INT32", (3, 0) if i < 24 else (3, 9), (5, 0) if i < 24 else (5, 3))
        for i in range(48)
    ],
    *[
        _v(f"output_double_register_{i}", "DOUBLE", (3, 0) if i < 24 else (3, 9), (5, 0) if i < 24 else (5, 3))
        for i in range(48)
    ],
    *[
        _v(f"input_double_register_{i}", "DOUBLE", (3, 0) if i < 24 else (3, 9), (5, 0) if i < 24 else (5, 3))
        for i in range(48)
    ],
]

_INPUTS: list[Variable] = [
    _v("speed_slider_mask", "UINT32"),
    _v("speed_slider_fraction", "DOUBLE"),
    _v("standard_digital_output_mask", "UINT8"),
    _v("standard_digital_output", "UINT8"),
    _v("configurable_digital_output_mask", "UINT8"),
    _v("configurable_digital_output", "UINT8"),
    _v("tool_digital_output_mask", "UINT8"),
    _v("tool_digital_output", "UINT8"),
    _v("standard_analog_output_mask", "UINT8"),
    _v("standard_analog_output_type", "UINT8"),
    _v("standard_analog_output_0", "DOUBLE"),
    _v("standard_analog_output_1", "DOUBLE"),
    _v("input_bit_registers0_to_31", "UINT32"),
    _v("input_bit_registers32_to_63", "UINT32"),
    _v("external_force_torque", "VECTOR6D", (3, 3), (5, 0)),
    _v("ft_rtde_input_enable", "BOOL", None, (5, 9)),
    *[_v(f"input_bit_register_{i}", "BOOL", (3, 9), (5, 3)) for i in range(64, 128)],
    *[
        _v(f"input_int_register_{i}", "INT32", (3, 0) if i < 24 else (3, 9), (5, 0) if i < 24 else (5, 3))
        for i in range(48)
    ],
    *[
        _v(f"input_double_register_{i}", "DOUBLE", (3, 0) if i < 24 else (3, 9), (5, 0) if i < 24 else (5, 3))
        for i in range(48)
    ],
]

OUTPUTS: dict[str, Variable] = {v.name: v for v in _OUTPUTS}
INPUTS: dict[str, Variable] = {v.name: v for v in _INPUTS}


def output_type(name: str, version: Version) -> str:
    """RTDE type of an output field for this controller version, or ``NOT_FOUND``."""
    var = OUTPUTS.get(name)
    return var.type if var is not None and var.available(version) else "NOT_FOUND"


def input_type(name: str, version: Version) -> str:
    """RTDE type of an input field for this controller version, or ``NOT_FOUND``."""
    var = INPUTS.get(name)
    return var.type if var is not None and var.available(version) else "NOT_FOUND"


def default_value(typ: str) -> object:
    """The zero of an RTDE type."""
    if typ in ("VECTOR6D", "VECTOR3D"):
        return (0.0,) * (6 if typ == "VECTOR6D" else 3)
    if typ in ("VECTOR6INT32", "VECTOR6UINT32"):
        return (0,) * 6
    if typ == "DOUBLE":
        return 0.0
    if typ == "BOOL":
        return False
    return 0
