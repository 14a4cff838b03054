"""The statistical tier's paired tests on real other-path runs: false alarms and 2 % / 5 % shifts.

Usage: ``python benchmarks/paired_power.py --keep DIR [--baseline FILE] [--record]`` where DIR
is the measurement folder of ``nmpcbench baseline studies/quick.toml --out FILE --keep DIR``
(its ``path_*`` folders: the recorded seeds on other evaluation paths).

For every path measurement and every cell, the paired tests of the check
(:func:`nmpcbench.study.baseline_runs.paired`, at the baseline's per-test level) compare the
path's runs with the baseline's recorded runs: as they are (a false alarm if any test fails),
and with every run's ISE of that cell multiplied by 1 + d, d = 0.02 and 0.05 (caught if the
cell's paired ISE test fails). This checks the simulated smallest detected shift of each cell
(the baseline's ``[[cell]]`` rows) on the measured path changes themselves. With ``--record``
writes ``benchmarks/results/paired_power.json``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIFTS = (0.02, 0.05)


def main(argv: list[str] | None = None) -> int:
    from nmpcbench.study import baseline
    from nmpcbench.study import baseline_runs as tiers
    from nmpcbench.study.runner import load_records, load_study_dir

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", type=Path, required=True)
    ap.add_argument("--baseline", type=Path, default=ROOT / "studies/baselines/quick.toml")
    sys.path.insert(0, str(Path(__file__).parent))
    from _results import add_output_args, output_path, write_results

    add_output_args(ap, "paired_power.json")
    args = ap.parse_args(argv)
    folders = sorted(args.keep.glob("path_*"))
    if not folders:
        print(f"--keep {args.keep}: no path_* measurement folders there", file=sys.stderr)
        return 2
    base = baseline.load(args.baseline)
    cells = tiers.cells_of(base.runs_recorded)
    table: dict[str, dict] = {f"{c} / {k}": {"false_alarms": 0, **{str(d): 0 for d in SHIFTS}}
                              for c, k in cells}
    for folder in folders:
        now = tiers.run_values(load_records(folder, load_study_dir(folder)))
        for (comp, ctrl), runs in cells.items():
            row = table[f"{comp} / {ctrl}"]
            own = {r.key: now[r.key] for r in runs if r.key in now}
            fails, _ = tiers.paired(own, runs, base.alpha)
            row["false_alarms"] += bool(fails)
            for d in SHIFTS:
                moved = {k: replace(v, values={**v.values, "ISE": v.values["ISE"] * (1 + d)})
                         for k, v in own.items()}
                fails, _ = tiers.paired(moved, runs, base.alpha)
                row[str(d)] += any(f.what == "paired ISE" for f in fails)
    n = len(folders)
    print(f"{len(folders)} path measurements, alpha {base.alpha:.3g} per test\n")
    print(f"{'cell':40s} {'false alarms':>12s} " + " ".join(f"{'caught +' + str(d):>12s}"
                                                           for d in SHIFTS))
    for cell, row in table.items():
        print(f"{cell:40s} {row['false_alarms']:>8d}/{n:<3d} " + " ".join(
            f"{row[str(d)]:>8d}/{n:<3d}" for d in SHIFTS))
    if True:  # the committed benchmarks/results only with --record
        write_results(output_path(args),
                      {"command": "python benchmarks/paired_power.py " + " ".join(
                          argv if argv is not None else sys.argv[1:]),
                       "paths": [f.name for f in folders], "alpha": base.alpha,
                       "cells": table})
    return 0


if __name__ == "__main__":
    sys.exit(main())
