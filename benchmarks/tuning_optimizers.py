"""Which sampler of the tuning phase reaches the best held-out score for a fixed budget.

Four cases, each one controller with its declared search space (``tune = "default"``):
PID on the CSTR 6.5 min, NMPC+EKF on the cart and spring 6 s, MPPI on the CSTR 6.5 min and
the robust CACC (five weights) on the CSTR 6.5 min. Per
case and sampler (``tpe``: Optuna's TPE, ``de``: scipy's differential evolution, ``sobol``:
scrambled Sobol points, the space-filling reference), and per sampler seed, the study's
tuning phase (:func:`nmpcbench.study.tuning.tune_study`, the same code ``nmpcbench run``
uses) tunes on seeds 10000.. with ``--budget`` closed-loop runs; the best parameters are then
scored on different held-out seeds 20000.. (``--held-out`` runs). Lower held-out mean ISE is
better; the sampler seeds average out a sampler's luck.

    python benchmarks/tuning_optimizers.py                       # prints the table
    python benchmarks/tuning_optimizers.py --record              # and writes the JSON

    python benchmarks/tuning_optimizers.py --show                # the recorded JSON again

Results: benchmarks/results/tuning_optimizers.json (with ``--record`` only). The summary gives
each sampler's held-out ISE as a ratio to the best sampler of the case (ties, such as the
NMPC's plateau of input-saturated plans on the cart, count 1 for all).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import add_output_args, default_path, output_path, write_results

from nmpcbench.study.load import load_study
from nmpcbench.study.runner import cell_run
from nmpcbench.study.samplers import SAMPLERS, mean_score
from nmpcbench.study.tuning import evaluator, tune_study

CASES = {
    "PID on cstr 6.5min": ('plant = "cstr"\ncase = "6.5min"', 'name = "pid"'),
    "NMPC+EKF on cart_spring 6s": ('plant = "cart_spring"\ncase = "6s"',
                                   'name = "nmpc"\nestimator = "ekf"'),
    "MPPI on cstr 6.5min": ('plant = "cstr"\ncase = "6.5min"', 'name = "mppi"'),
    "CACC (robust) on cstr 6.5min": ('plant = "cstr"\ncase = "6.5min"',
                                     'name = "cacc"\nparams = { variant = "robust" }'),
}
HELD_OUT_FIRST = 20_000


def _study_text(variant: str, controller: str, sampler: str, seed: int, budget: int,
                n_seeds: int) -> str:
    return (f'[study]\nname = "bench"\nruns = 1\nseed = 0\n[study.tuning]\nbudget = {budget}\n'
            f'seeds = {{ start = 10000, count = {n_seeds} }}\nsampler = "{sampler}"\n'
            f'sampler_seed = {seed}\n[[variant]]\nlabel = "case"\n{variant}\n'
            f'[[controller]]\nlabel = "C"\n{controller}\ntune = "default"\n')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=int, default=90, help="closed-loop runs per tuning")
    ap.add_argument("--seeds", type=int, default=3, help="tuning seeds per candidate")
    ap.add_argument("--held-out", type=int, default=10, help="held-out runs of the best")
    ap.add_argument("--repeats", type=int, default=3, help="sampler seeds per sampler")
    ap.add_argument("--workers", type=int, default=2)
    add_output_args(ap, "tuning_optimizers.json")
    ap.add_argument("--show", action="store_true", help="summarize the recorded JSON only")
    args = ap.parse_args()
    if args.show:
        show(summarize(json.loads(default_path("tuning_optimizers.json", True)
                                  .read_text())["rows"]))
        return
    rows = []
    held = tuple(range(HELD_OUT_FIRST, HELD_OUT_FIRST + args.held_out))
    with tempfile.TemporaryDirectory() as tmp, evaluator(args.workers) as evaluate:
        for case, (variant, controller) in CASES.items():
            for sampler in SAMPLERS:
                for rep in range(args.repeats):
                    path = Path(tmp) / f"s{len(rows)}.toml"
                    path.write_text(_study_text(variant, controller, sampler, rep,
                                                args.budget, args.seeds))
                    study = load_study(path)
                    t0 = time.perf_counter()
                    tuned = tune_study(study, None, workers=args.workers, progress=False)
                    tune_s = time.perf_counter() - t0
                    v = tuned.variants[0]
                    scores = evaluate([cell_run(tuned, v, "C", s, i)
                                       for i, s in enumerate(held)])
                    ise = [float(r["metrics"].get("ISE", np.nan)) if r["status"] == "ok"
                           else np.nan for r in scores]
                    x = tuned.tuned[0]
                    rows.append({"case": case, "sampler": sampler, "sampler_seed": rep,
                                 "tuning_value": x.value, "candidates": x.candidates,
                                 "held_out_ise": mean_score(ise, 1e9),
                                 "held_out_diverged": int(np.sum(~np.isfinite(ise))),
                                 "params": x.params, "tune_s": tune_s})
                    print(f"{case:28s} {sampler:6s} seed {rep}: tuned {x.value:.5g}, held-out "
                          f"{rows[-1]['held_out_ise']:.5g} ({tune_s:.0f} s)", flush=True)
    summary = summarize(rows)
    print(f"\nheld-out mean ISE, mean over {args.repeats} sampler seeds (budget {args.budget} "
          f"runs, {args.seeds} tuning seeds, {args.held_out} held-out seeds from "
          f"{HELD_OUT_FIRST}); in parentheses the ratio to the best sampler of the case:")
    show(summary)
    write_results(output_path(args), {"settings": {k: (str(v) if isinstance(v, Path) else v)
                                                   for k, v in vars(args).items()},
                                      "rows": rows, "summary": summary})


def summarize(rows: list[dict]) -> dict:
    """Per case and sampler the mean held-out ISE and its ratio to the case's best sampler;
    per sampler the mean and the worst of those ratios (1 = best on every case)."""
    cases = list(dict.fromkeys(r["case"] for r in rows))
    per_case = {}
    for case in cases:
        means = {s: float(np.mean([r["held_out_ise"] for r in rows
                                   if r["case"] == case and r["sampler"] == s]))
                 for s in SAMPLERS}
        best = min(means.values())
        per_case[case] = {s: {"held_out_ise": m, "ratio": m / best} for s, m in means.items()}
    ratios = {s: [per_case[c][s]["ratio"] for c in cases] for s in SAMPLERS}
    return {"cases": per_case,
            "mean_ratio": {s: float(np.mean(r)) for s, r in ratios.items()},
            "worst_ratio": {s: float(np.max(r)) for s, r in ratios.items()}}


def show(summary: dict) -> None:
    for case, by in summary["cases"].items():
        print(f"  {case:30s} " + "  ".join(f"{s} {v['held_out_ise']:.6g} ({v['ratio']:.3f})"
                                           for s, v in by.items()))
    print("  mean ratio: " + "  ".join(f"{s} {v:.3f}" for s, v in
                                       summary["mean_ratio"].items())
          + "; worst ratio: " + "  ".join(f"{s} {v:.3f}" for s, v in
                                         summary["worst_ratio"].items()))


if __name__ == "__main__":
    main()
