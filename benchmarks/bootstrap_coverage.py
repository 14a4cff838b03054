"""How many pairs does a paired BCa bootstrap interval need to mean what it says?

Usage: ``python benchmarks/bootstrap_coverage.py [--reps 1000] [--out PATH | --record]``

The summary's paired differences (``nmpcbench.study.statistics.paired_difference``) give a
95 % BCa interval of the mean difference only from ``MIN_PAIRS`` pairs on. This script measures
the interval's coverage (how often it contains the true mean) by simulation, for sample sizes
n = 4..50 and three distributions of paired differences:

- ``normal``: N(0.3, 1);
- ``lognormal``: exp(N(0, 1)), skewed like the differences of a positive criterion;
- ``outliers``: N(0, 1) with probability 0.85, else 10 + N(0, 1): a controller that now and
  then fails badly (a quench, a diverging estimate), the shape of CACC's ISE differences.

A nominal 95 % interval that covers 90 % of the time is still usable; much below that, the
caption's "95 %" would be a claim the numbers do not back. Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.study.statistics import paired_difference

SIZES = (4, 6, 8, 10, 12, 15, 20, 30, 50)


def draw(kind: str, rng: np.random.Generator, n: int) -> np.ndarray:
    if kind == "normal":
        return rng.normal(0.3, 1.0, n)
    if kind == "lognormal":
        return np.exp(rng.normal(0.0, 1.0, n))
    bad = rng.random(n) < 0.15
    return rng.normal(0.0, 1.0, n) + 10.0 * bad


TRUE_MEAN = {"normal": 0.3, "lognormal": float(np.exp(0.5)), "outliers": 1.5}


def coverage(kind: str, n: int, reps: int, seed: int) -> dict:
    rng = np.random.default_rng([seed, n, len(kind)])
    hits = defined = 0
    widths = []
    for _ in range(reps):
        d = draw(kind, rng, n)
        res = paired_difference(d, np.zeros(n), rng, min_pairs=2)
        if not res.has_interval:
            continue
        defined += 1
        hits += res.lo <= TRUE_MEAN[kind] <= res.hi
        widths.append(res.hi - res.lo)
    return {"n": n, "coverage": hits / max(defined, 1), "defined": defined / reps,
            "median_width": float(np.median(widths)) if widths else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    add_output_args(ap, "bootstrap_coverage.json")
    args = ap.parse_args()
    results = {kind: [coverage(kind, n, args.reps, args.seed) for n in SIZES]
               for kind in TRUE_MEAN}
    print(f"coverage of the nominal 95 % paired BCa interval, {args.reps} replications")
    print("   n  " + "  ".join(f"{k:>10s}" for k in results))
    for i, n in enumerate(SIZES):
        print(f"{n:4d}  " + "  ".join(f"{results[k][i]['coverage']:10.3f}" for k in results))
    write_results(output_path(args), {"reps": args.reps, "seed": args.seed,
                                      "confidence": 0.95, "results": results})


if __name__ == "__main__":
    main()
