"""Outcomes of the CSTR 15 min cells with and without a declared preview, cell by cell.

The CSTR 15 min staircases are the only multi-set-point cases of the shipped studies, so the
only cells whose outcome the preview can change. This script takes the CSTR 15 min variants
of ``studies/choices.toml`` (three staircases) and ``studies/paper_table5.toml`` (rows 4-6),
runs them twice over the same seeds as the studies (base seed 0, ``--runs`` of them): once as
shipped (no preview declared: the band over the last quarter of every plateau, the test before
preview was allowed) and once with ``preview = 10`` samples (0.5 min), Table 2's T_p on the
CSTR, the horizon NMPC, CACC, MPPI and PF-MPC already use there (so no controller sees less or
more than before, which the bit-identical ISE of every run confirms). The preview length was
fixed from Table 2, never from these seeds' outcomes.

    python benchmarks/success_preview.py --runs 10     # JSON in benchmarks/results/
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.pipeline import run_study
from nmpcbench.study.load import load_study

ROOT = Path(__file__).resolve().parents[1]
PREVIEW = 10  # samples: Table 2's T_p of the CSTR


def _cstr15_only(src: Path, preview: int | None, out: Path) -> Path:
    """``src`` with only its CSTR 15 min variants, no figures, and optionally a preview."""
    text = src.read_text()
    head, *blocks = re.split(r"(?m)^(?=\[\[variant\]\]|\[\[controller\]\]|\[study\])", text)
    keep = [b for b in blocks if not b.startswith("[[variant]]") or 'case = "15min"' in b]
    text = head + "".join(keep)
    text = re.sub(r'(?m)^paper_values = "([^"]+)"',
                  lambda m: f'paper_values = "{(src.parent / m.group(1)).resolve()}"', text)
    text = re.sub(r"(?m)^figures = .*$", "figures = []", text)
    if preview is not None:
        text = text.replace("[study]\n", f"[study]\npreview = {preview}\n", 1)
    out.write_text(text)
    return out


def compare(study: str, runs: int, tmp: Path) -> list[dict]:
    src = ROOT / "studies" / study
    res = {}
    for mode, preview in (("before", None), ("after", PREVIEW)):
        path = _cstr15_only(src, preview, tmp / f"{src.stem}_{mode}.toml")
        res[mode] = run_study(load_study(path, runs=runs), tmp / f"{src.stem}_{mode}",
                              workers=1, progress=False, plots=False).runs
    m = res["before"].merge(res["after"], on=["variant", "controller", "seed"],
                            suffixes=("_before", "_after"))
    same = bool(np.array_equal(m["ISE_before"], m["ISE_after"], equal_nan=True))
    rows = []
    for (variant, controller), g in m.groupby(["variant", "controller"], sort=False):
        rows.append({
            "study": study, "variant": variant, "controller": controller, "runs": len(g),
            "before": g["outcome_before"].value_counts().to_dict(),
            "after": g["outcome_after"].value_counts().to_dict(),
            "changed": int((g["outcome_before"] != g["outcome_after"]).sum()),
            "ise_bit_identical": same,
        })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    add_output_args(ap, "success_preview.json")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for study in ("choices.toml", "paper_table5.toml"):
            rows += compare(study, args.runs, Path(tmp))
    for r in rows:
        print(f"{r['study']:18s} {r['variant']:28s} {r['controller']:22s} before {r['before']}"
              f"  after {r['after']}  changed {r['changed']}/{r['runs']}")
    out = write_results(output_path(args), {"preview_samples": PREVIEW, "runs": args.runs,
                                            "seed": 0, "cells": rows})
    print(f"written {out}")


if __name__ == "__main__":
    main()
