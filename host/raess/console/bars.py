"""Text bars (speed against the allowed speed; force with the tissue profile's ε_L / ε_H marks)."""

from __future__ import annotations

from dataclasses import dataclass

from rich.text import Text

FILL = "█"
EMPTY = "·"


def _col(value: float, full: float, width: int) -> int:
    if full <= 0:
        return 0
    return max(0, min(width, round(value / full * width)))


def speed_bar(speed: float, allowed: float, width: int = 40) -> Text:
    """``speed`` on a scale whose end is ``allowed`` (over the allowed speed, the bar is full and red)."""
    over = allowed >= 0 and speed > allowed + 1e-9
    n = width if over else _col(speed, allowed, width)
    style = "bold red" if over else ("green" if allowed > 0 else "red")
    out = Text("[")
    out.append(FILL * n, style=style)
    out.append(EMPTY * (width - n), style="dim")
    out.append("]")
    return out


@dataclass(frozen=True)
class ForceBar:
    """A force bar: the magnitude filled, ε_L and ε_H marked at their columns on a common scale."""

    magnitude: float
    eps_low: float
    eps_high: float
    width: int = 48

    @property
    def full_scale(self) -> float:
        """The bar's right end: 1.5 ε_H (or the magnitude, if above), so both marks are always inside."""
        return max(1.5 * self.eps_high, self.magnitude, 1e-6)

    @property
    def low_col(self) -> int:
        return min(_col(self.eps_low, self.full_scale, self.width), self.width - 1)

    @property
    def high_col(self) -> int:
        return min(_col(self.eps_high, self.full_scale, self.width), self.width - 1)

    def zone_style(self) -> str:
        if self.magnitude >= self.eps_high:
            return "bold red"
        if self.magnitude >= self.eps_low:
            return "dark_orange"
        return "green"

    def render(self) -> Text:
        filled = _col(self.magnitude, self.full_scale, self.width)
        out = Text("[")
        for i in range(self.width):
            if i == self.low_col:
                out.append("L", style="bold black on dark_orange")
            elif i == self.high_col:
                out.append("H", style="bold white on red")
            elif i < filled:
                out.append(FILL, style=self.zone_style())
            else:
                out.append(EMPTY, style="dim")
        out.append("]")
        return out
