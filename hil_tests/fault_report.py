"""The fault catalogue's report (HIL suite): each fault injected in the end-to-end suites, its
expected safe reaction, and the reaction time measured on the world's own record, against its allowance.

Tests add rows through the session fixture ``catalogue`` (hil_tests/conftest.py); at the end of the session
the rows are written as ``fault_catalogue.json``, a Markdown table and a bar chart of reaction time against
allowance, into ``$RAESS_HIL_REPORT`` (``make hil`` sets it to ``reports/hil``) or the session's temporary
directory.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path


@dataclass
class FaultResult:
    fault: str  # what was injected
    reaction: str  # the expected safe reaction
    measured_ms: float | None  # reaction time on the world's record; None: no reaction is due (rejected, no effect)
    allowance_ms: float | None  # the bound it is checked against (from config/raess.toml)
    ok: bool
    detail: str = ""


@dataclass
class Catalogue:
    rows: list[FaultResult] = field(default_factory=list)

    def add(self, fault: str, reaction: str, measured_s: float | None, allowance_s: float | None, ok: bool,
            detail: str = "") -> None:  # fmt: skip
        def ms(v: float | None) -> float | None:
            return None if v is None else (round(v * 1000.0, 1) if math.isfinite(v) else math.inf)

        self.rows.append(FaultResult(fault, reaction, ms(measured_s), ms(allowance_s), bool(ok), detail))

    def write(self, out: Path) -> Path | None:
        if not self.rows:
            return None
        out.mkdir(parents=True, exist_ok=True)
        data = [asdict(r) for r in self.rows]
        (out / "fault_catalogue.json").write_text(json.dumps(data, indent=1, default=str))
        header = "| fault | expected safe reaction | measured | allowance | verdict |"
        lines = ["# Fault catalogue (HIL, world record)", "", header, "|---|---|---|---|---|"]

        def cell(v: float | None) -> str:
            return "—" if v is None else f"{v:.0f} ms"

        for r in self.rows:
            verdict = "ok" if r.ok else f"**FAILED** {r.detail}"
            lines.append(f"| {r.fault} | {r.reaction} | {cell(r.measured_ms)} | {cell(r.allowance_ms)} | {verdict} |")
        (out / "fault_catalogue.md").write_text("\n".join(lines) + "\n")
        self._plot(out / "fault_catalogue.png")
        return out

    def _plot(self, path: Path) -> None:
        timed = [r for r in self.rows if r.measured_ms is not None and math.isfinite(r.measured_ms)]
        if not timed:
            return
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 0.45 * len(timed) + 1.2))
        y = range(len(timed))
        ax.barh(list(y), [r.measured_ms for r in timed], color=["tab:green" if r.ok else "tab:red" for r in timed])
        for i, r in enumerate(timed):
            if r.allowance_ms is not None:
                ax.plot([r.allowance_ms] * 2, [i - 0.4, i + 0.4], color="black", lw=2)
        ax.set_yticks(list(y), [r.fault for r in timed])
        ax.invert_yaxis()
        ax.set_xlabel("reaction time on the world's record (ms); black: allowance")
        ax.set_title("Fault catalogue: measured reaction against allowance")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
