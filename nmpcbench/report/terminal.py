"""The comparison table as printed on a terminal: at most 120 columns.

``nmpcbench run`` prints this summary (``--wide`` prints the full Markdown of
:mod:`nmpcbench.report.tables`); the files (``table.md``, ``table.tex``, ``table.csv``,
``summary.json``) always keep every column. Per comparison, one row per controller: finite runs
of recorded, success rate, the mean of each criterion over the finite runs and the median step
time; the paper's rows indented below the controller they belong to.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from nmpcbench.core.metrics import CRITERIA
from nmpcbench.study.summary import Comparison, Summary

#: the widest line the terminal summary prints
WIDTH = 120


def _num(x: float | None) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.4g}"


def _rows(comp: Comparison) -> list[list[str]]:
    rows = []
    paper = {p.name: p for p in comp.paper}
    for c in comp.cells:
        success = "—" if not c.recorded else f"{100 * c.success_rate:.0f} %"
        rows.append([c.controller, f"{c.finite}/{c.recorded}", success]
                    + [_num(c.stat(k).mean if c.stat(k).n else None) for k in CRITERIA]
                    + [_num(c.time_median_ms)])
        if c.paper in paper:
            vals = paper[c.paper].values
            rows.append([f"  paper: {c.paper}", "", ""]
                        + [_num(vals.get(k)) for k in CRITERIA] + [""])
    for p in comp.paper:
        if p.ours is None:
            rows.append([f"  paper: {p.name}", "", ""]
                        + [_num(p.values.get(k)) for k in CRITERIA] + [""])
    return rows


def _fit(head: Sequence[str], rows: list[list[str]], width: int) -> list[str]:
    """Columns padded to their content; the first (labels) cut with '…' to fit ``width``."""
    cols = [max(len(r[i]) for r in [list(head), *rows]) for i in range(len(head))]
    room = width - (sum(cols[1:]) + 2 * (len(cols) - 1))
    cols[0] = max(8, min(cols[0], room))

    def cell(text: str, i: int) -> str:
        if len(text) > cols[i]:
            text = text[: cols[i] - 1] + "…"
        return text.ljust(cols[i]) if i == 0 else text.rjust(cols[i])

    return ["  ".join(cell(t, i) for i, t in enumerate(r)) for r in [list(head), *rows]]


def terminal(s: Summary, width: int = WIDTH) -> str:
    """The summary of every comparison within ``width`` columns (module docstring)."""
    unit = "" if s.convention == "sum" else " × dt"
    out = [f"Study {s.study!r}: means over the finite runs ({s.convention} convention{unit})"
           [:width], "(std, medians, paired differences, every column: table.md, or --wide)"]
    for comp in s.comparisons:
        head = ["controller", "runs", "success", *CRITERIA, "t med [ms]"]
        out += ["", f"{comp.label} (error in {comp.report_unit}, time in {comp.time_unit})"
                [:width]]
        out += _fit(head, _rows(comp), width)
    return "\n".join(out)
