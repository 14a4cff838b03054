"""Which tuning metric gives the higher held-out success rate at equal budget: ``ISE`` (the
default) or ``success+ISE`` (failed seeds first, :mod:`nmpcbench.study.tuning_metric`).

Cases: cells of ``studies/benchmarks_tuned.toml`` that failed its equal-budget ISE tuning
(their settings: that file), by default MPPI on the Van de Vusse set point, PF-MPC on the
minimum-phase quadruple tank and MPPI on the cart-pole stabilize. Per case and metric the
study's own tuner (:func:`nmpcbench.study.tuning.tune_cell`, Optuna TPE, sampler seeds
0..``--repeats``-1, started from the untuned parameters, as ``nmpcbench run`` does) spends
``--budget`` closed-loop runs on seeds 10000.. (``--seeds`` per candidate); the chosen
parameters, and the untuned ones beside them, are then run on evaluation seeds 20000..
(``--eval``, ``--eval-first-seed``), which no tuning saw and no shipped study evaluates (the
metric of ``studies/benchmarks_tuned_success.toml`` is chosen from them). Both metrics
see the same candidates until their scores first order them differently; a run both ask for
is run once (same spec, same result: runs are deterministic).

    python benchmarks/tuning_metrics.py                 # prints the table
    python benchmarks/tuning_metrics.py --record        # and writes the JSON
    python benchmarks/tuning_metrics.py --budget 48 --seeds 3 --repeats 3 --record  # recorded

Results: benchmarks/results/tuning_metrics.json (with ``--record`` only).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.study.load import load_study
from nmpcbench.study.runner import RunSpec, cell_run
from nmpcbench.study.spec import Study, Variant
from nmpcbench.study.tuning import cell_dims, evaluator, tune_cell, untuned_point

STUDY = Path(__file__).resolve().parent.parent / "studies" / "benchmarks_tuned.toml"
CASES = {
    "MPPI on Van de Vusse": ("Van de Vusse set point", "MPPI"),
    "PF-MPC on quadruple tank min. phase": ("quadruple tank minimum phase", "PF-MPC"),
    "MPPI on cart-pole stabilize": ("cart-pole stabilize", "MPPI"),
}
METRICS = ("ISE", "success+ISE")


def _cell(study: Study, variant: str, label: str, metric: str, budget: int,
          n_seeds: int, sampler_seed: int = 0) -> tuple[Study, Variant]:
    """The study reduced to one cell, tuned with ``metric``, ``budget`` and the sampler
    seeded with ``sampler_seed``."""
    assert study.tuning is not None
    v = next(x for x in study.variants if x.label == variant)
    v = dataclasses.replace(v, controllers=(label,))
    t = dataclasses.replace(study.tuning, metric=metric, budget=budget,
                            seeds=tuple(range(10_000, 10_000 + n_seeds)),
                            sampler_seed=sampler_seed)
    return dataclasses.replace(study, variants=(v,), tuning=t), v


def _held_out(evaluate: Any, study: Study, v: Variant, label: str, params: dict | None,
              n_eval: int, first: int) -> dict[str, Any]:
    seeds = range(first, first + n_eval)
    scores = evaluate([cell_run(study, v, label, s, i, params) for i, s in enumerate(seeds)])
    outcomes = [str(r.get("outcome")) for r in scores]
    ise = [float(r["metrics"]["ISE"]) for r in scores
           if r.get("status") == "ok" and np.isfinite(r["metrics"].get("ISE", np.nan))]
    return {"success": outcomes.count("success"), "runs": n_eval,
            "failures": {o: outcomes.count(o) for o in sorted(set(outcomes)) if o != "success"},
            "median_ise": float(np.median(ise)) if ise else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=24, help="tuning runs per case and metric")
    ap.add_argument("--seeds", type=int, default=2, help="tuning seeds per candidate")
    ap.add_argument("--eval", type=int, default=10, help="evaluation seeds per case")
    ap.add_argument("--eval-first-seed", type=int, default=20_000,
                    help="first evaluation seed (default 20000: apart from the tuning seeds "
                         "10000.. and from every shipped study's evaluation seeds)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1, help="sampler seeds 0..REPEATS-1")
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    add_output_args(ap, "tuning_metrics.json")
    args = ap.parse_args()
    base = load_study(STUDY)
    rows: list[dict[str, Any]] = []
    memo: dict[RunSpec, dict[str, Any]] = {}  # by the run without its index
    with evaluator(args.workers) as run_all:
        def evaluate(specs: list[RunSpec]) -> list[dict[str, Any]]:
            keys = [dataclasses.replace(s, index=0) for s in specs]
            todo = list(dict.fromkeys(k for k in keys if k not in memo))
            for k, r in zip(todo, run_all(todo) if todo else [], strict=True):
                memo[k] = r
            return [memo[k] for k in keys]

        for case in args.cases:
            variant, label = CASES[case]
            study, v = _cell(base, variant, label, METRICS[0], args.budget, args.seeds)
            t0 = time.perf_counter()
            untuned = _held_out(evaluate, study, v, label, None, args.eval, args.eval_first_seed)
            print(f"{case}: untuned {untuned['success']}/{args.eval} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
            for rep, metric in ((r, m) for r in range(args.repeats) for m in METRICS):
                study, v = _cell(base, variant, label, metric, args.budget, args.seeds, rep)
                t0 = time.perf_counter()
                start = untuned_point(study, v, label, cell_dims(study, label))
                x = tune_cell(study, v, label, evaluate, start=start)
                held = _held_out(evaluate, study, v, label, x.params, args.eval,
                                args.eval_first_seed)
                rows.append({"case": case, "metric": metric, "sampler_seed": rep,
                             "params": x.params, "tuning_value": x.value,
                             "candidates": x.candidates, "untuned": untuned, "held_out": held,
                             "seconds": time.perf_counter() - t0})
                print(f"  {metric:12s} seed {rep} held-out success {held['success']}/"
                      f"{args.eval} (median ISE {held['median_ise']}, failures "
                      f"{held['failures']}), tuned {x.value:.5g}: {x.params} "
                      f"({rows[-1]['seconds']:.0f} s)", flush=True)
    total = {m: sum(r["held_out"]["success"] for r in rows if r["metric"] == m)
             for m in METRICS}
    n = args.eval * len(args.cases) * args.repeats
    untuned = sum(r["untuned"]["success"] for r in rows
                  if r["metric"] == METRICS[0] and r["sampler_seed"] == 0)
    print("\nheld-out success over the cases and sampler seeds: " + ", ".join(
        f"{m} {k}/{n}" for m, k in total.items()) + f" (untuned: {untuned}/"
        f"{args.eval * len(args.cases)}); budget {args.budget} runs on {args.seeds} tuning "
        f"seeds per case, metric and sampler seed ({args.repeats})")
    write_results(output_path(args), {
        "settings": {k: (str(x) if isinstance(x, Path) else x) for k, x in vars(args).items()},
        "note": "measured on a shared, loaded 2-core machine; seconds are wall time",
        "rows": rows, "held_out_success": total, "held_out_runs": n,
        "untuned_success": untuned, "untuned_runs": args.eval * len(args.cases)})


if __name__ == "__main__":
    main()
