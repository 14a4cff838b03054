"""The smallest change a regression baseline catches, per row kind, measured two ways.

Usage: ``python benchmarks/baseline_sensitivity.py --dir RESULTS [--baseline FILE]
[--out PATH | --record]`` where RESULTS is a results folder of the baseline's study and seeds
(e.g. the ``recorded`` folder of ``nmpcbench baseline ... --keep DIR``; it is not modified).

1. Records: for every row of the baseline, the row's quantity is scaled in every run of its
   cell by 1 + d (a statistic moves by d) or k runs change outcome (a count moves by k), the
   smallest |d| or k that fails the check is searched for, and the real check on the mutated
   records confirms that it fails while just inside it passes. Reported per row kind (smooth or
   chaotic cell) as the median and the range over the rows.
2. Parameters: real runs of the study with a controller parameter perturbed (only that
   controller's runs re-run, into a copy of RESULTS): the relative move of its mean ISE and
   whether the check fails.

Prints tables and writes JSON (default ``results/benchmarks/baseline_sensitivity.json``; the
committed ``benchmarks/results/baseline_sensitivity.json`` only with ``--record``).
"""

from __future__ import annotations

import argparse
import copy
import math
import shutil
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.study import baseline
from nmpcbench.study.load import load_study
from nmpcbench.study.runner import load_records, run_study
from nmpcbench.study.summary import summarize, summarize_dir

ROOT = Path(__file__).resolve().parents[1]
NO_BOOT = 10**9  # min_pairs: skip the bootstrap, the check does not read it
PERTURB = [("PID", {"gain_scale": 1 - 1e-4}), ("PID", {"gain_scale": 0.999}),
           ("PID", {"gain_scale": 0.99}), ("NMPC+EKF", {"horizon": 9}),
           ("CACC (robust)", {"w_prior": 0.99}), ("CACC (robust)", {"w_prior": 0.9}),
           ("CACC (robust)", {"w_prior": 0.5}), ("CACC", {"N": 9}), ("CACC", {"N": 5})]


def fails(study, records, base: baseline.Baseline, row: baseline.Row) -> bool:
    s = summarize(study, records, min_pairs=NO_BOOT)
    cell = s.comparison(row.comparison).cell(row.controller)
    return not row.accepts(baseline.observed(cell, row.kind, row.quantity))


def scaled(records, row, d):
    out = []
    for r in records:
        if (r["variant"], r["controller"]) == (row.comparison, row.controller) and \
                row.quantity in r.get("metrics", {}):
            r = copy.deepcopy(r)
            r["metrics"][row.quantity] *= 1 + d
        out.append(r)
    return out


def moved(records, row, k: int, up: bool):
    """k runs of the row's cell moved into (``up``) or out of the row's outcome; for the
    ``finite`` row, k finite runs marked diverged. None if the cell has too few such runs."""
    cell = [r for r in records if (r["variant"], r["controller"]) == (row.comparison,
                                                                      row.controller)]
    if row.kind == "finite":
        if up:
            return None
        pick = [r for r in cell if r["outcome"] not in ("diverged", "error")]
        change = {"status": "diverged", "outcome": "diverged"}
    elif up:
        pick = [r for r in cell if r["outcome"] != row.quantity]
        change = {"outcome": row.quantity}
    else:
        pick = [r for r in cell if r["outcome"] == row.quantity]
        change = {"outcome": "off_target" if row.quantity != "off_target" else "hot_branch"}
    if len(pick) < k:
        return None
    chosen = {id(r) for r in pick[:k]}
    return [{**r, **change} if id(r) in chosen else r for r in records]


def smallest_count(study, records, base, row) -> int | None:
    best = None
    for up in (True, False):
        for k in range(1, int(row.hi - row.lo) + 3):
            recs = moved(records, row, k, up)
            if recs is None:
                break
            if fails(study, recs, base, row):
                best = k if best is None else min(best, k)
                break
    return best


def smallest_scale(study, records, base, row) -> float | None:
    edge = row.hi / row.value - 1 if row.value > 0 else (row.hi - row.value)
    if not math.isfinite(edge) or row.value <= 0:
        return None
    out, inn = scaled(records, row, 1.05 * edge), scaled(records, row, 0.95 * edge)
    if fails(study, out, base, row) and not fails(study, inn, base, row):
        return edge
    return math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", required=True)
    ap.add_argument("--baseline", default=str(ROOT / "studies" / "baselines" / "quick.toml"))
    add_output_args(ap, "baseline_sensitivity.json")
    ap.add_argument("--no-runs", action="store_true", help="skip the parameter perturbations")
    args = ap.parse_args()
    base = baseline.load(args.baseline)
    study, records, _ = summarize_dir(args.dir)
    smooth = {(r.comparison, r.controller) for r in base.rows
              if r.kind == "outcome" and r.quantity == "success" and r.lo == r.hi}
    by_kind: dict[str, list] = defaultdict(list)
    for row in base.rows:
        if math.isnan(row.value):
            continue
        cls = "smooth" if (row.comparison, row.controller) in smooth else "chaotic"
        if row.kind in ("mean", "median"):
            d = smallest_scale(study, records, base, row)
            if d is not None:
                by_kind[f"{row.kind} ({cls})"].append((row, d))
        elif row.kind != "recorded":
            k = smallest_count(study, records, base, row)
            if k is not None:
                by_kind[f"{row.kind} ({cls})"].append((row, k))
    report: dict = {"baseline": args.baseline, "dir": args.dir, "rows": {}}
    print(f"smallest change that fails ({args.baseline}):")
    print("  recorded: 1 missing run (every cell; exact)")
    for kind, items in sorted(by_kind.items()):
        vals = np.asarray([v for _, v in items], float)
        ok = vals[np.isfinite(vals)]
        unit = " runs" if kind.startswith(("outcome", "finite")) else ""
        fmt = (lambda x: f"{x:.0f}") if unit else (lambda x: f"{100 * x:.3g} %")
        print(f"  {kind:22s} median {fmt(np.median(ok))}{unit}, range {fmt(ok.min())}"
              f"..{fmt(ok.max())}{unit} over {ok.size} rows"
              f"{'' if ok.size == vals.size else f', {vals.size - ok.size} unconfirmed'}")
        report["rows"][kind] = [{"comparison": r.comparison, "controller": r.controller,
                                 "quantity": r.quantity, "smallest": v} for r, v in items]
    named = {}
    for (comp, ctrl, q) in [("cart and spring 16 s", "PID", "ISE"), ("CSTR 6.5 min", "PID",
                            "ISE"), ("CSTR 6.5 min", "CACC (robust)", "ISE"),
                            ("cart and spring 16 s", "CACC (robust)", "ISE"),
                            ("CSTR 6.5 min", "CACC", "ISE")]:
        for kind in ("mean", "median"):
            hit = [v for k, items in by_kind.items() if k.startswith(kind) for r, v in items
                   if (r.comparison, r.controller, r.quantity) == (comp, ctrl, q)]
            if hit:
                named[f"{comp} / {ctrl} {kind} {q}"] = hit[0]
                print(f"  {comp} / {ctrl} {kind} {q}: {100 * hit[0]:.3g} %")
    report["named"] = named
    if not args.no_runs:
        report["parameters"] = perturbations(args.dir, study, records, base)
    write_results(output_path(args), report, default=str)


def perturbations(folder, study, records, base) -> list[dict]:
    out = []
    print("parameter perturbations (real runs; mean ISE move, check):")
    src = Path(study.path).resolve()
    for label, params in PERTURB:
        text = src.read_text().replace('paper_values = "paper/table5.csv"',
                                       f'paper_values = "{src.parent}/paper/table5.csv"')
        head = f'label = "{label}"\n'
        i = text.index(head)
        j = text.find("\n[[", i)
        block = text[i:j if j > 0 else len(text)]
        extra = ", ".join(f"{k} = {v!r}" for k, v in params.items())
        if "params = {" in block:
            new = block.replace("params = { ", f"params = {{ {extra}, ", 1)
        else:
            new = block.rstrip("\n") + f"\nparams = {{ {extra} }}\n"
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / src.name
            path.write_text(text.replace(block, new))
            shutil.copytree(folder, Path(tmp) / "out")
            changed = load_study(path)
            run_study(changed, Path(tmp) / "out", workers=2, progress=False)
            recs = load_records(Path(tmp) / "out", changed)
            s = summarize(changed, recs, min_pairs=NO_BOOT)
        fails_, _, _ = baseline.check(s, base)
        old = summarize(study, records, min_pairs=NO_BOOT)
        for comp in s.comparisons:
            a = comp.cell(label).criteria["ISE"].mean
            b = old.comparison(comp.label).cell(label).criteria["ISE"].mean
            hit = sorted({f.what for f in fails_ if (f.comparison, f.controller) ==
                          (comp.label, label)})
            out.append({"controller": label, "params": params, "comparison": comp.label,
                        "mean_ise_move": a / b - 1, "failed": hit})
            verdict = ("FAILS: " + ", ".join(hit[:4]) + (" ..." if len(hit) > 4 else "")
                       if hit else "passes")
            print(f"  {label} {params} on {comp.label}: mean ISE {100 * (a / b - 1):+.3g} %, "
                  f"{verdict}")
    return out


if __name__ == "__main__":
    main()
