"""NMPC benchmark: solve and estimator times per solver / estimator / plant, PF time against the
number of particles, and the closed-loop criteria of NMPC with each estimator beside the paper's
Table 5. Prints tables and writes JSON.

    python benchmarks/bench_nmpc.py [--repeats 3] [--seeds 5]
                                    [--out PATH | --record]
                                    [--only timing|estimators|criteria]

Timing: wall time of ``controller.step`` in closed loop (median and 95th percentile over all
steps of all repeats, ms). "solve" rows use the ``true`` estimator (x_hat = x: the step is the
NLP solve plus ~10 us of bookkeeping); "step" rows add the EKF (what a control step costs).
Estimator rows time ``update`` alone on an open-loop run at u0. Run on a quiet machine: these
numbers scale with load. Criteria use the ``sum`` convention of Table 5 (errors in the
plant's report unit, time in its time unit), mean and std over seeds; ``succ`` is the share of
seeds classified as success (:mod:`nmpcbench.core.outcome`).
"""

from __future__ import annotations

import argparse
import csv
import platform
import sys
import time
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.metrics import CRITERIA, evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import controller_rng, make_problem, noise_realization, simulate
from nmpcbench.plugins.registry import create_controller, create_estimator, create_plant

HERE = Path(__file__).parent
PLANTS = [("cstr", "6.5min"), ("cart_spring", "16s"), ("quadrotor", "case1"),
          ("quadrotor", "case2")]
SOLVERS = [("ipopt", "-"), ("sqp", "qrqp"), ("sqp", "osqp"), ("sqp", "hpipm"),
           ("rti", "qrqp"), ("rti", "hpipm"), ("fatrop", "-")]
CASES = [("cstr", "6.5min", "gaussian", ("cstr", "6.5")), ("cstr", "6.5min", "uniform", None),
         ("cstr", "15min", "gaussian", ("cstr", "15")),
         ("cart_spring", "6s", "gaussian", ("cart_spring", "6")),
         ("cart_spring", "16s", "gaussian", ("cart_spring", "16")),
         ("quadrotor", "case1", "gaussian", ("quadrotor", "10")),
         ("quadrotor", "case2", "gaussian", None)]


def _ms(times: list[float]) -> tuple[float, float]:
    a = np.asarray(times) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


def bench_solvers(repeats: int) -> list[dict]:
    rows = []
    for name, case in PLANTS:
        plant = create_plant(name, case)
        for solver, qp in SOLVERS:
            if qp == "osqp" and name == "quadrotor":
                continue  # nonconvex QP (indefinite exact Hessian): osqp fails every solve
            for kind, est in (("solve", "true"), ("step", "ekf")):
                if plant.full_state and est != "true":
                    continue
                params = {"solver": solver, "estimator": est}
                if qp != "-":
                    params["qp_solver"] = qp
                times, iters, fb = [], [], 0
                for r in range(repeats):
                    run = simulate(plant, create_controller("nmpc", params), r)
                    times += list(run.step_time[1:])  # step 0 includes first-call setup
                    iters += [i["iter"] for i in run.info]
                    fb += sum(i["fallback"] for i in run.info)
                med, p95 = _ms(times)
                rows.append({"plant": name, "case": case, "solver": solver, "qp": qp,
                             "what": kind, "median_ms": med, "p95_ms": p95,
                             "iter_median": float(np.median(iters)), "fallbacks": int(fb),
                             "steps": len(times)})
                print(f"  {name:11s} {case:6s} {solver:5s} {qp:5s} {kind:5s} median "
                      f"{med:7.3f} ms  p95 {p95:7.3f} ms  iter {np.median(iters):4.1f}  "
                      f"fallbacks {fb}", flush=True)
    return rows


def _time_estimator(plant, name, params, repeats, n_steps=200) -> tuple[float, float]:
    problem = make_problem(plant)
    model, times = problem.model, []
    for r in range(repeats):
        W, V = noise_realization(plant, r, n_steps)
        est = create_estimator(name, params)
        est.build(problem)
        est.reset(controller_rng(r))
        x = plant.x0.copy()
        for k in range(n_steps):
            y = model.measure(x, V[k])
            t0 = time.perf_counter()
            est.update(k, y, plant.u0)
            if k:
                times.append(time.perf_counter() - t0)
            x = model.step(x, plant.u0, W[k])
    return _ms(times)


def bench_estimators(repeats: int) -> list[dict]:
    rows = []
    for name, case in PLANTS:
        plant = create_plant(name, case)
        if plant.full_state:
            continue
        for est, params in (("ekf", {}), ("ukf", {}), ("pf", {"n_particles": 500})):
            med, p95 = _time_estimator(plant, est, params, repeats)
            rows.append({"plant": name, "case": case, "estimator": est, "params": params,
                         "median_ms": med, "p95_ms": p95})
            print(f"  {name:11s} {case:6s} {est:4s} {params!s:24s} median {med:7.3f} ms  p95 "
                  f"{p95:7.3f} ms", flush=True)
    plant = create_plant("cstr")
    for N in (100, 250, 500, 1000, 2000, 5000):
        med, p95 = _time_estimator(plant, "pf", {"n_particles": N}, repeats)
        rows.append({"plant": "cstr", "case": "6.5min", "estimator": "pf",
                     "params": {"n_particles": N}, "median_ms": med, "p95_ms": p95})
        print(f"  cstr pf N = {N:5d}: median {med:7.3f} ms  p95 {p95:7.3f} ms", flush=True)
    return rows


def _table5() -> dict[tuple[str, str], list[dict]]:
    text = (HERE.parent / "studies" / "paper" / "table5.csv").read_text()
    lines = [ln for ln in text.splitlines()
             if ln.strip() and not ln.startswith("#")]
    out: dict[tuple[str, str], list[dict]] = {}
    for row in csv.DictReader(lines):
        out.setdefault((row["problem"], row["horizon"]), []).append(row)
    return out


def bench_criteria(seeds: int, solver: str) -> list[dict]:
    paper, rows = _table5(), []
    for name, case, noise, key in CASES:
        plant = create_plant(name, case, noise)
        ests = ["true"] if plant.full_state else ["ekf", "ukf", "pf"]
        ctrls = [("nmpc", {"solver": solver, "estimator": e}) for e in ests]
        ctrls += [("lqr", {}), ("pid", {})]
        print(f"\n  {name} {case} ({noise} noise), {seeds} seeds, sum convention, "
              f"{plant.reference.report_unit}, time in {plant.time_unit}")
        print("    " + f"{'controller':34s}" + "".join(f"{c:>18s}" for c in CRITERIA)
              + "   succ")
        for ctrl, params in ctrls:
            ms, outcome = [], []
            for seed in range(seeds):
                run = simulate(plant, create_controller(ctrl, params), seed)
                ms.append(evaluate(run, "sum"))
                outcome.append(classify(run, plant))
            vals = {c: np.array([m[c] for m in ms]) for c in CRITERIA}
            label = f"{ctrl}+{params.get('estimator', 'auto')}"
            succ = outcome.count("success") / seeds
            rows.append({"plant": name, "case": case, "noise": noise, "controller": ctrl,
                         "params": params, "mean": {c: float(np.nanmean(v))
                                                    for c, v in vals.items()},
                         "std": {c: float(np.nanstd(v)) for c, v in vals.items()},
                         "success_rate": succ, "outcomes": outcome})
            print("    " + f"{label:34s}" + "".join(
                f"{np.nanmean(v):10.4g} ±{np.nanstd(v):6.2g}" for v in vals.values())
                + f"   {succ:.2f}", flush=True)
        for prow in paper.get(key, []) if key else []:
            print("    " + f"{'paper: ' + prow['controller']:34s}" + "".join(
                f"{float(prow[c]):10.4g}        " for c in CRITERIA))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--criteria-solver", default="sqp",
                    help="NMPC solver for the criteria (all converge to the same optimum)")
    ap.add_argument("--only", choices=["timing", "estimators", "criteria"])
    add_output_args(ap, "bench_nmpc.json")
    args = ap.parse_args(argv)
    result = {"machine": platform.platform(), "python": sys.version.split()[0],
              "repeats": args.repeats, "seeds": args.seeds}
    if args.only in (None, "timing"):
        print("NMPC step time (closed loop, horizon = Table 2's T_p):")
        result["solvers"] = bench_solvers(args.repeats)
    if args.only in (None, "estimators"):
        print("\nEstimator update time (open loop at u0):")
        result["estimators"] = bench_estimators(args.repeats)
    if args.only in (None, "criteria"):
        print("\nClosed-loop criteria (mean ± std over seeds) beside the paper's Table 5:")
        result["criteria"] = bench_criteria(args.seeds, args.criteria_solver)
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
