"""Table 5, ours beside the paper's, one compact table per comparison (for REPRODUCTION.md).

    python studies/analysis/reproduction_tables.py results/paper_table5 \
        [--out studies/recorded/reproduction_tables.json]

For every comparison of a results folder of ``studies/paper_table5.toml`` (or any study with
paper values) this prints a markdown table: per controller the success rate, and for each of
the four criteria the mean over the finite runs with the median in brackets; under a
controller that stands beside a paper row, that row, and the ratio ours / paper of the means
(and of the medians) where the scenario and the convention are established (``COMPARABLE``);
elsewhere "not comparable" with the reason. Then, for each comparison, where each paper row
ranks among our rows by mean ISE. The full tables (std, IQR, paired differences, constraint
violations) are in the folder's ``table.md``; these are the numbers REPRODUCTION.md quotes.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import nmpcbench as nb

CRITERIA = ("ISE", "IAE", "ITSE", "ITAE")

#: per paper problem: the criteria whose ours/paper ratio means something, and why the others
#: do not. A ratio needs the paper's scenario and convention; where either is ours or unknown
#: the two numbers measure different things.
COMPARABLE: dict[str, tuple[tuple[str, ...], str]] = {
    "cstr": ((), "the set point C_ref = 0.10 mol/l and the 15 min staircase are ours; the paper "
                 "gives neither"),
    "cart_spring": ((), "with explicit Euler at dt = 0.4 s samples 0 and 1 alone give sum-ISE "
                        ">= 11.18 for any input, above the paper's rows; its discretization or "
                        "force bound differed"),
    "quadrotor": (("ISE", "IAE"), "ITSE and ITAE: the paper's time unit is unknown (seconds "
                                  "or samples)"),
}


def _g(v: float) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:.4g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="results folder of the Table 5 study")
    ap.add_argument("--out", type=Path, help="JSON output (default DIR/reproduction_tables.json)")
    args = ap.parse_args()
    res = nb.load_results(args.dir)
    cells = res.cells
    out = []
    for comp in res.summary.comparisons:
        paper = {p.name: p.values for p in comp.paper}
        rows: list[dict] = []
        notes: list[str] = []
        print(f"\n#### {comp.label}\n")
        print("| controller | success | " + " | ".join(f"{c} mean [median]" for c in CRITERIA)
              + " |")
        print("|---|---|" + "---|" * len(CRITERIA))
        for cell in comp.cells:
            c = cells[(cells.variant == comp.label) & (cells.controller == cell.controller)]
            if c.empty:
                continue
            c = c.iloc[0]
            row = {"controller": cell.controller, "success_rate": float(c.success_rate),
                   "finite": int(c.finite), "expected": int(c.expected)}
            for k in CRITERIA:
                row[k] = {"mean": float(c[f"{k}_mean"]), "median": float(c[f"{k}_median"])}
            vals = " | ".join(f"{_g(row[k]['mean'])} [{_g(row[k]['median'])}]"
                              for k in CRITERIA)
            print(f"| {cell.controller} | {100 * row['success_rate']:.0f} % | {vals} |")
            if cell.paper and cell.paper in paper:
                p = paper[cell.paper]
                row["paper"] = {"name": cell.paper, **{k: float(p[k]) for k in CRITERIA}}
                ok, why = COMPARABLE.get(comp.plant, ((), "no scenario on record"))
                row["ratio_mean"] = {k: row[k]["mean"] / p[k] for k in ok}
                row["ratio_median"] = {k: row[k]["median"] / p[k] for k in ok}
                row["not_comparable"] = {"criteria": [k for k in CRITERIA if k not in ok],
                                         "reason": why}
                pv = " | ".join(f"**{_g(p[k])}** (×{row['ratio_mean'][k]:.2g} "
                                f"[×{row['ratio_median'][k]:.2g}])" if k in ok
                                else f"**{_g(p[k])}** (n/c)" for k in CRITERIA)
                print(f"| &nbsp;&nbsp;paper: {cell.paper} (ours/paper) | | {pv} |")
                if len(ok) < len(CRITERIA):
                    note = f"n/c: not comparable: {why}"
                    if note not in notes:
                        notes.append(note)
            rows.append(row)
        for note in notes:
            print(f"\n{note}.")
        ranked = sorted((r for r in rows if math.isfinite(r["ISE"]["mean"])),
                        key=lambda r: r["ISE"]["mean"])
        ranks = {}
        for name, p in paper.items():
            below = [r["controller"] for r in ranked if r["ISE"]["mean"] < p["ISE"]]
            ranks[name] = below
            print(f"\npaper row {name!r} (ISE {_g(p['ISE'])}): {len(below)} of our "
                  f"{len(ranked)} rows have a lower mean ISE"
                  + (f" ({', '.join(below)})" if below else ""))
        out.append({"comparison": comp.label, "rows": rows, "paper_rank_by_ISE": ranks})
    path = args.out or args.dir / "reproduction_tables.json"
    path.write_text(json.dumps({"comparisons": out,
                                "command": f"python studies/analysis/reproduction_tables.py "
                                           f"{args.dir}"}, indent=1))
    print(f"\nwritten to {path}")


if __name__ == "__main__":
    main()
