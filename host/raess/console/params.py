"""Validation of an operator's firmware-parameter change against the configuration's ranges, before sending."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from raess.config import FirmwareParameter


@dataclass(frozen=True)
class ParamChoice:
    """What the console knows about one settable parameter (from ``raess.config.firmware_parameters``)."""

    param: FirmwareParameter

    @property
    def name(self) -> str:
        return self.param.name

    @property
    def low(self) -> float:
        return self.param.raw_min * self.param.scale

    @property
    def high(self) -> float:
        return self.param.raw_max * self.param.scale

    @property
    def whole(self) -> bool:
        return self.param.scale >= 1.0

    def describe(self) -> str:
        p = self.param
        unit = f" {p.unit}" if p.unit else ""
        return f"{p.key}: {_fmt(self.low)} .. {_fmt(self.high)}{unit} (configured {_fmt(p.value)}{unit})"


def _fmt(v: float) -> str:
    return f"{v:.6g}"


class ParamError(ValueError):
    """An operator's value the console refuses to send; the message says why."""


def validate(choices: Sequence[ParamChoice], name: str, text: str) -> tuple[str, float]:
    """``(name, value)`` to send, or :class:`ParamError` (unknown name, not a number, out of range)."""
    by_name = {c.name: c for c in choices}
    if name not in by_name:
        raise ParamError(f"unknown parameter {name!r}")
    c = by_name[name]
    try:
        value = float(text.strip())
    except ValueError:
        raise ParamError(f"{name}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise ParamError(f"{name}: {text.strip()!r} is not a finite number")
    if c.whole and value != round(value):
        raise ParamError(f"{name}: must be a whole number of {c.param.unit or 'units'}")
    raw = c.param.to_raw(value)
    if not c.param.raw_min <= raw <= c.param.raw_max:
        unit = f" {c.param.unit}" if c.param.unit else ""
        raise ParamError(f"{name}: {_fmt(value)}{unit} is outside {_fmt(c.low)} .. {_fmt(c.high)}{unit}; not sent")
    return name, value


def choices_from(params: Sequence[FirmwareParameter]) -> list[ParamChoice]:
    return [ParamChoice(p) for p in params]
