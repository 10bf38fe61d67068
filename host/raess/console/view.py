"""Status message -> text: pure functions, robust to missing keys (the host's schema may grow or lag)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rich.text import Text

from raess.console.bars import ForceBar, speed_bar

Status = Mapping[str, Any]

MODE_STYLE = {"FOLLOW": "-follow", "MOVE": "-follow", "HOLD": "-hold", "STOPPED": "-stopped", "CLEANING": "-cleaning"}
MODE_WORD = {"FOLLOW": "FOLLOWING", "MOVE": "MOVING", "HOLD": "HOLD", "STOPPED": "STOPPED", "CLEANING": "CLEANING"}
BANNER_CLASSES = (*MODE_STYLE.values(), "-lost", "-unknown")


def sub(d: Any, key: str) -> dict[str, Any]:
    """``d[key]`` if it is a mapping, else an empty one."""
    v = d.get(key) if isinstance(d, Mapping) else None
    return dict(v) if isinstance(v, Mapping) else {}


def num(v: Any, fmt: str = ".1f", missing: str = "—") -> str:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return missing
    return format(v, fmt)


def flag(v: Any, yes: str = "yes", no: str = "no", good: bool = True) -> Text:
    """A boolean as coloured text (``good``: whether True is the healthy value)."""
    if not isinstance(v, bool):
        return Text("—", style="dim")
    healthy = v if good else not v
    return Text(yes if v else no, style="green" if healthy else "bold red")


def vec(v: Any, fmt: str = "+.2f") -> str:
    if not isinstance(v, list | tuple) or not v:
        return "—"
    return "[" + ", ".join(num(x, fmt) for x in v) + "]"


@dataclass(frozen=True)
class Banner:
    text: str
    css_class: str


def banner(status: Status | None, connected: bool, silent_s: float | None = None) -> Banner:
    """The safety banner: mode (colour class) with its reason, or the connection state."""
    if not connected or status is None:
        if status is None and silent_s is None:
            return Banner("WAITING FOR HOST — no status received yet", "-lost")
        since = f" for {silent_s:.1f} s" if silent_s is not None else ""
        return Banner(f"CONNECTION LOST — no status from the host{since}; the robot state shown is stale", "-lost")
    mode = str(status.get("mode", "?"))
    reason = str(status.get("reason") or "")
    fw = sub(status, "firmware")
    word = MODE_WORD.get(mode, f"UNKNOWN MODE {mode!r}")
    parts = [word]
    if reason:
        code = status.get("status")
        parts.append(f"{reason} (status {code})" if isinstance(code, int) else reason)
    if mode == "STOPPED":
        fw_reason = fw.get("reason")
        if fw_reason and fw_reason != reason:
            parts.append(f"firmware: {fw_reason}")
        robot_safety = sub(status, "robot").get("safety")
        if robot_safety and robot_safety not in ("NORMAL", reason):
            parts.append(f"robot: {robot_safety}")
        if fw.get("latched"):
            parts.append("latched — clear with x")
    if status.get("inhibit"):
        parts.append("motion inhibited by the console (f)")
    return Banner(" — ".join(parts), MODE_STYLE.get(mode, "-unknown"))


def latched_reason(status: Status | None) -> str:
    """The stop reason an operator clear refers to: the firmware's latched reason, else the host's."""
    if not status:
        return ""
    fw = sub(status, "firmware")
    return str(fw.get("reason") or status.get("reason") or "")


def _kv(out: Text, key: str, value: str | Text, width: int = 9) -> None:
    out.append(f"{key:<{width}}", style="bold")
    out.append(value if isinstance(value, Text) else Text(value))
    out.append("\n")


def robot_text(status: Status, v0_mm_s: float = 20.0) -> Text:
    r, a = sub(status, "robot"), sub(status, "allowed")
    out = Text()
    _kv(out, "TCP mm", vec(r.get("tcp_mm"), ".1f"))
    speed, allowed = r.get("speed_mm_s"), a.get("speed_mm_s")
    _kv(out, "speed", f"{num(speed)} of {num(allowed)} mm/s allowed")
    if isinstance(speed, int | float) and isinstance(allowed, int | float):
        out.append(speed_bar(float(speed), float(allowed), 34))
        out.append("\n")
    bits = r.get("safety_bits")
    bits_s = f"0x{bits:04x}" if isinstance(bits, int) else "—"
    _kv(out, "safety", f"{r.get('safety', '—')} ({bits_s})")
    _kv(out, "fresh", flag(r.get("fresh"), "fresh", "STALE"))
    return out


def _ratio_style(k: Any, k1: float, k2: float) -> str:
    if not isinstance(k, int | float):
        return "dim"
    return "bold red" if k >= k2 else ("dark_orange" if k >= k1 else "green")


def fixture_text(status: Status, bounds: Mapping[str, tuple[float, float]] | None = None) -> Text:
    """The fixture layer that limits the speed, and each constraint's ratio k (coloured against k1 / k2)."""
    a = sub(status, "allowed")
    bounds = bounds or {}
    out = Text()
    _kv(out, "limiting", f"{a.get('source', '—')}: {num(a.get('speed_mm_s'))} mm/s")
    _kv(out, "layer", str(a.get("layer", "—")))
    limits = a.get("limits")
    if not isinstance(limits, list) or not limits:
        out.append("no constraint reported\n", style="dim")
        return out
    out.append("constraint  ratio  mm/s  layer\n", style="dim")
    for lim in limits:
        if not isinstance(lim, Mapping):
            continue
        src = str(lim.get("source", "?"))
        k = lim.get("ratio")
        k1, k2 = bounds.get(src, (0.8, 1.0))
        out.append(f"{src[:11]:<12}", style="bold")
        out.append(f"k {num(k, '.2f'):>4}", style=_ratio_style(k, k1, k2))
        out.append(f" {num(lim.get('speed_mm_s')):>5}  {lim.get('layer', '—')}\n")
    return out


def tracker_text(status: Status) -> Text:
    tr = sub(status, "tracker")
    out = Text()
    tools = tr.get("tools")
    if isinstance(tools, Mapping) and tools:
        for name, seen in tools.items():
            out.append(f"{name:<11}", style="bold")
            out.append_text(flag(seen, "visible", "MISSING"))
            out.append("\n")
    else:
        out.append("no tools reported\n", style="dim")
    _kv(out, "rate", f"{num(tr.get('rate_hz'))} Hz")
    _kv(out, "fresh", flag(tr.get("fresh"), "fresh", "STALE"))
    if tr.get("error"):
        _kv(out, "error", Text(str(tr["error"]), style="bold red"))
    return out


def firmware_text(status: Status) -> Text:
    fw = sub(status, "firmware")
    out = Text()
    _kv(out, "heartbeat", flag(fw.get("fresh"), "fresh", "STALE"), 10)
    _kv(out, "state", f"{fw.get('state', '—')} ({fw.get('mode', '—')})", 10)
    _kv(out, "reason", str(fw.get("reason") or "—"), 10)
    _kv(out, "latched", flag(fw.get("latched"), "LATCHED", "no", good=False), 10)
    _kv(out, "permit", flag(fw.get("permit"), "granted", "WITHDRAWN"), 10)
    up = fw.get("uptime_ms")
    _kv(out, "uptime", f"{up / 1000:.1f} s" if isinstance(up, int | float) and not isinstance(up, bool) else "—", 10)
    rej = fw.get("rejected")
    _kv(out, "rejected", Text(str(rej) if rej is not None else "—", style="bold red" if rej else ""), 10)
    ff = fw.get("fault_flags")
    _kv(out, "faults", f"0x{ff:02x}" if isinstance(ff, int) else "—", 10)
    return out


def force_bar_for(status: Status, profiles: Mapping[str, Mapping[str, Any]] | None = None) -> ForceBar | None:
    """The force bar, with the active profile's ε values (status, else the configuration by profile name)."""
    f = sub(status, "force")
    lo, hi = f.get("eps_low_n"), f.get("eps_high_n")
    prof = (profiles or {}).get(str(f.get("profile")))
    if not isinstance(lo, int | float) and prof:
        lo = prof.get("eps_low_n")
    if not isinstance(hi, int | float) and prof:
        hi = prof.get("eps_high_n")
    if not isinstance(lo, int | float) or not isinstance(hi, int | float):
        return None
    mag = f.get("magnitude")
    return ForceBar(float(mag) if isinstance(mag, int | float) else 0.0, float(lo), float(hi), width=64)


def force_text(status: Status, profiles: Mapping[str, Mapping[str, Any]] | None = None) -> Text:
    f = sub(status, "force")
    out = Text()
    _kv(out, "profile", str(f.get("profile", "—")))
    _kv(out, "|F|", f"{num(f.get('magnitude'), '.2f')} N   zone {f.get('zone', '—')}")
    _kv(out, "F xyz", f"[{num(f.get('fx'), '+.2f')}, {num(f.get('fy'), '+.2f')}, {num(f.get('fz'), '+.2f')}] N")
    bar = force_bar_for(status, profiles)
    if bar is None:
        out.append("no thresholds reported\n", style="dim")
        return out
    out.append(bar.render())
    out.append("\n")
    out.append(f"L = ε_L {bar.eps_low:.2f} N   H = ε_H {bar.eps_high:.2f} N   scale {bar.full_scale:.1f} N\n")
    return out


def pedals_text(status: Status) -> Text:
    p, imu = sub(status, "pedals"), sub(status, "imu")
    out = Text()
    for side, role in (("left", "dead-man"), ("right", "clean")):
        state = flag(p.get(side), "HELD", "released")
        _kv(out, side, Text.assemble(state, f"  {role:<9} #{p.get(side + '_presses', '—')}"), 7)
    _kv(out, "accel", vec(imu.get("accel")) + " m/s²", 7)
    _kv(out, "gyro", vec(imu.get("gyro")) + " rad/s", 7)
    return out


def loop_text(status: Status) -> Text:
    s, st = sub(status, "strategy"), sub(status, "stats")
    out = Text()
    _kv(out, "strategy", f"D_IE {num(s.get('d_ie_mm'), '.0f')} mm, θ_IE {num(s.get('theta_ie_deg'), '.0f')}°")
    _kv(out, "cycles", str(st.get("cycles", "—")))
    misses = st.get("deadline_misses")
    _kv(out, "misses", Text(str(misses if misses is not None else "—"), style="bold red" if misses else ""))
    _kv(out, "p99", f"{num(st.get('p99_compute_ms'), '.2f')} ms")
    _kv(out, "host t", num(status.get("t"), ".2f"))
    return out


def world_text(reply: Mapping[str, Any] | None) -> Text:
    """The simulated world's ``status`` reply (simulation only)."""
    out = Text()
    if not reply:
        out.append("no reply from the world yet\n", style="dim")
        return out
    if not reply.get("ok"):
        out.append(str(reply.get("error", "world refused")) + "\n", style="bold red")
        return out
    w = reply.get("result")
    if not isinstance(w, Mapping):
        return out
    _kv(out, "t", num(w.get("t"), ".2f"))
    _kv(out, "tip", vec(w.get("tip_mm"), "+.1f") + " mm")
    _kv(out, "force", vec(w.get("force_n")) + " N")
    _kv(out, "permit", flag(w.get("permit"), "granted", "WITHDRAWN"))
    _kv(out, "pedals", f"left {'HELD' if w.get('left') else 'up'}  right {'HELD' if w.get('right') else 'up'}  (1/2)")
    return out
