"""CACC over many seeds: success rates, mean criteria beside the paper's Table 5, N_t effect.

Usage: ``python benchmarks/study_cacc.py [--seeds 50] [--out PATH | --record] [--nt-seeds 20]``

For every case of the paper (CSTR 6.5 and 15 min with Gaussian and uniform noise, cart and
spring 6 and 16 s, quadrotor cases 1 and 2) and both variants, runs seeds 0..S-1 and reports
the outcome counts of ``nmpcbench.core.outcome.classify`` (success, diverged, quench, hot_branch,
off_target), the mean and median of ISE, IAE, ITSE, ITAE (``sum`` convention, the paper's) over
the runs that did not diverge, the estimation RMSE, and the paper's Table 5 row where there is
one. Then the effect of N_t (top ants of eq. 19) on the CSTR 6.5 min case.
"""

from __future__ import annotations

import argparse
import collections
import csv
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.metrics import CRITERIA, evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = [  # plant, case, noise, Table 5 key (problem, horizon)
    ("cstr", "6.5min", "gaussian", ("cstr", "6.5")),
    ("cstr", "6.5min", "uniform", ("cstr", "6.5")),
    ("cstr", "15min", "gaussian", ("cstr", "15")),
    ("cstr", "15min", "uniform", ("cstr", "15")),
    ("cart_spring", "6s", "gaussian", ("cart_spring", "6")),
    ("cart_spring", "16s", "gaussian", ("cart_spring", "16")),
    ("quadrotor", "case1", "gaussian", ("quadrotor", "10")),
    ("quadrotor", "case2", "gaussian", None),
]
TABLE5 = Path("/work/shared/paper/table5.csv")


def table5() -> dict:
    if not TABLE5.exists():
        return {}
    rows = [ln for ln in TABLE5.read_text().splitlines() if ln and not ln.startswith("#")]
    return {(r["problem"], r["horizon"]): {c: float(r[c]) for c in CRITERIA}
            for r in csv.DictReader(rows) if r["controller"] == "CACC"}


def run_case(name, case, noise, params, seeds) -> dict:
    plant = create_plant(name, case, noise)
    outcomes, crit, rmse = collections.Counter(), [], []
    for seed in seeds:
        run = simulate(plant, create_controller("cacc", params), seed)
        outcomes[classify(run, plant)] += 1
        m = evaluate(run, "sum")
        crit.append([m[c] for c in CRITERIA])
        rmse.append([m[f"rmse_{s.name}"] for s in plant.states])
    crit, rmse = np.array(crit), np.array(rmse)
    ok = np.all(np.isfinite(crit), axis=1)
    return {
        "plant": name, "case": case, "noise": noise, "params": params, "n_runs": len(seeds),
        "outcomes": dict(outcomes), "success_rate": outcomes["success"] / len(seeds),
        "n_finite": int(ok.sum()),
        "mean": dict(zip(CRITERIA, np.mean(crit[ok], 0).tolist() if ok.any() else [None] * 4,
                         strict=True)),
        "median": dict(zip(CRITERIA, np.median(crit[ok], 0).tolist() if ok.any() else
                           [None] * 4, strict=True)),
        "rmse_mean": dict(zip([s.name for s in plant.states],
                              np.nanmean(rmse, 0).tolist(), strict=True)),
    }


def fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--nt-seeds", type=int, default=20)
    add_output_args(ap, "study_cacc.json")
    args = ap.parse_args()
    paper = table5()
    res = {"convention": "sum", "seeds": args.seeds, "cases": [], "N_t": []}
    print(f"CACC over {args.seeds} seeds; criteria: mean over non-diverged runs, 'sum' "
          "convention (paper's Table 5); paper row below ours")
    for name, case, noise, key in CASES:
        for variant in ("paper", "robust"):
            r = run_case(name, case, noise, {"variant": variant}, range(args.seeds))
            r["table5"] = paper.get(key) if key else None
            res["cases"].append(r)
            print(f"{name} {case} {noise:8s} {variant:6s} success {r['success_rate']:.0%} "
                  f"{r['outcomes']}  mean " + " ".join(fmt(r["mean"][c]) for c in CRITERIA)
                  + "  rmse " + " ".join(f"{k} {v:.3g}" for k, v in r["rmse_mean"].items()))
        if key and paper.get(key):
            print(f"{'':36s}Table 5 CACC: " + " ".join(fmt(paper[key][c]) for c in CRITERIA))
    print("\nEffect of N_t (eq. 19) on the CSTR 6.5 min case, Gaussian noise")
    for variant in ("paper", "robust"):
        for nt in (1, 2, 4, 8, 16):
            r = run_case("cstr", "6.5min", "gaussian", {"variant": variant, "N_t": nt},
                         range(args.nt_seeds))
            res["N_t"].append(r)
            print(f"  {variant:6s} N_t {nt:2d}: success {r['success_rate']:.0%}  mean ISE "
                  f"{fmt(r['mean']['ISE'])}  ITAE {fmt(r['mean']['ITAE'])}  rmse C "
                  f"{r['rmse_mean']['C']:.3g}")
    write_results(output_path(args), res, indent=2)


if __name__ == "__main__":
    main()
