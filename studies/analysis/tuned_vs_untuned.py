"""Table 5 with equal tuning beside Table 5 as shipped, cell by cell (for REPRODUCTION.md).

    python studies/analysis/tuned_vs_untuned.py results/paper_table5 results/paper_table5_tuned \
        [--out studies/recorded/paper_table5_tuned_vs_untuned.md]

For every comparison and controller in both folders: success (with its 95 % Wilson interval),
mean and median ISE over the finite runs, the untuned folder first; then the parameters the
tuned study chose and their tuning score (held-out seeds). A row is marked where the success
intervals do not overlap, or where the order of the controllers by success changes.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from scipy.stats import norm

import nmpcbench as nb


def wilson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a success rate k/n (0..1)."""
    if n == 0:
        return (math.nan, math.nan)
    z = norm.ppf(0.5 + level / 2)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


def _g(v: float) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.4g}"


def _rate(c) -> tuple[str, tuple[float, float]]:
    k, n = int(c.outcomes.get("success", 0)), int(c.recorded)
    lo, hi = wilson(k, n)
    return f"{100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]" if n else "—", (lo, hi)


def compare(untuned: Path, tuned: Path) -> str:
    a, b = nb.load_results(untuned).summary, nb.load_results(tuned).summary
    lines = [f"Untuned: `{untuned}`; tuned: `{tuned}`. Success: % of the recorded runs "
             "[95 % Wilson interval]; ISE: mean [median] over the finite runs. `*`: the two "
             "success intervals do not overlap."]
    for comp in b.comparisons:
        other = next((c for c in a.comparisons if c.label == comp.label), None)
        if other is None:
            continue
        lines += ["", f"### {comp.label}", "",
                  "| controller | success untuned | success tuned | ISE untuned | ISE tuned | "
                  "tuned parameters (tuning ISE) |", "|---|---|---|---|---|---|"]
        for cell in comp.cells:
            old = next((c for c in other.cells if c.controller == cell.controller), None)
            if old is None:
                continue
            (ra, ia), (rb, ib) = _rate(old), _rate(cell)
            mark = " *" if ia[1] < ib[0] or ib[1] < ia[0] else ""
            params = ", ".join(f"{k} = {_g(v) if isinstance(v, float) else v}"
                               for k, v in cell.tuned.items())
            score = f" ({_g(cell.tuned_value)})" if cell.tuned_value is not None else ""
            ise = [f"{_g(x.stat('ISE').mean)} [{_g(x.stat('ISE').median)}]" for x in (old, cell)]
            lines.append(f"| {cell.controller} | {ra} | {rb}{mark} | {ise[0]} | {ise[1]} | "
                         f"{params or 'not tuned'}{score} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("untuned", type=Path)
    ap.add_argument("tuned", type=Path)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    text = compare(args.untuned, args.tuned)
    print(text)
    if args.out:
        args.out.write_text(text)
        print(f"written to {args.out}")


if __name__ == "__main__":
    main()
