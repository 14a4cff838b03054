"""CACC closed loop with the numpy and the fused inner loop: do their statistics agree?

Usage: ``python benchmarks/compare_inner_loops.py [--seeds 20] [--out PATH | --record]``

The two inner loops (``Config.inner_loop``) consume the same random numbers and agree to
rounding on one step (``tests/test_cacc_fused.py``), but the colony amplifies rounding (a
1-ulp change of J moves one step's output by ~1e-10, see the package docstring), so closed-loop
runs of the same seed drift apart after a few steps. What must agree is the statistics: for
every case and variant, seeds 0..S-1 are run with both loops (same plant noise, same
controller stream per seed) and the script reports the outcome counts, the mean ISE (``sum``
convention) with its standard error over the seeds, the paired difference of ISE in units of
its standard error, and how many runs stayed within 1e-6 of each other in u.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = [("cstr", "6.5min"), ("cstr", "15min"), ("cart_spring", "6s"), ("cart_spring", "16s"),
         ("quadrotor", "case1"), ("quadrotor", "case2")]
LOOPS = ("numpy", "fused")


def compare(name: str, case: str, variant: str, seeds: range) -> dict:
    """Both inner loops on seeds; outcome counts, ISE statistics and the paired difference."""
    plant = create_plant(name, case)
    out: dict = {"plant": name, "case": case, "variant": variant, "n_runs": len(seeds)}
    ise = {il: [] for il in LOOPS}
    outcomes = {il: collections.Counter() for il in LOOPS}
    close = 0
    for seed in seeds:
        runs = {il: simulate(plant, create_controller("cacc", {"variant": variant,
                                                               "inner_loop": il}), seed)
                for il in LOOPS}
        for il, run in runs.items():
            outcomes[il][classify(run, plant)] += 1
            ise[il].append(evaluate(run, "sum")["ISE"])
        du = np.abs(runs["numpy"].u - runs["fused"].u)
        close += bool(np.all(np.nan_to_num(du, nan=np.inf) < 1e-6))
    for il in LOOPS:
        v = np.array(ise[il])
        ok = np.isfinite(v)
        out[il] = {"outcomes": dict(outcomes[il]),
                   "success_rate": outcomes[il]["success"] / len(seeds),
                   "ise_mean": float(np.mean(v[ok])) if ok.any() else None,
                   "ise_se": float(np.std(v[ok], ddof=1) / np.sqrt(ok.sum()))
                   if ok.sum() > 1 else None}
    a, b = np.array(ise["numpy"]), np.array(ise["fused"])
    ok = np.isfinite(a) & np.isfinite(b)
    d = b[ok] - a[ok]
    se = float(np.std(d, ddof=1) / np.sqrt(d.size)) if d.size > 1 else float("nan")
    out["paired_ise_diff"] = float(np.mean(d)) if d.size else None
    out["paired_ise_diff_in_se"] = float(np.mean(d) / se) if se > 0 else None
    out["runs_identical_to_1e-6"] = close
    return out


def fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--cases", default="", help="only these plant/case, comma separated "
                    "(e.g. quadrotor/case1)")
    ap.add_argument("--variants", default="paper,robust")
    add_output_args(ap, "compare_inner_loops.json")
    args = ap.parse_args()
    res = {"seeds": args.seeds, "convention": "sum", "cases": []}
    print(f"CACC, numpy vs fused inner loop, seeds 0..{args.seeds - 1}: success counts, mean "
          "ISE +- standard error, paired ISE difference (fused - numpy) in standard errors")
    wanted = set(args.cases.split(",")) if args.cases else None
    for name, case in CASES:
        if wanted and f"{name}/{case}" not in wanted:
            continue
        for variant in args.variants.split(","):
            r = compare(name, case, variant, range(args.seeds))
            res["cases"].append(r)
            cells = [f"{il} {r[il]['outcomes'].get('success', 0):2d}/{args.seeds} ISE "
                     f"{fmt(r[il]['ise_mean'], '.4g')} +- {fmt(r[il]['ise_se'], '.2g')} "
                     f"{dict(r[il]['outcomes'])}" for il in LOOPS]
            print(f"{name:11s} {case:6s} {variant:6s} " + " | ".join(cells)
                  + f" | paired diff {fmt(r['paired_ise_diff_in_se'], '+.2f')} SE, identical runs "
                    f"{r['runs_identical_to_1e-6']}", flush=True)
    write_results(output_path(args), res, indent=2)


if __name__ == "__main__":
    main()
