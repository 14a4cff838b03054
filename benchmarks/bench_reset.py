"""Build and reset times of every shipped controller and estimator.

Construction apart from execution: ``build(problem)`` constructs everything once per
(configuration, plant variant, duration); ``reset(rng)`` starts an episode and should cost at
most 1 ms. Per controller and estimator, on the CSTR (every one) and on one case of each other
plant where the construction differs (cart and spring: the PF and CACC's joint mode on another
model; quadrotor case 1: control-only CACC and the true state; case 2: the stabilizer):

- build: median seconds of ``build(problem)`` of a fresh instance, with the compiled-library
  cache warm (every Function compiled once before timing; the cold first build, which runs
  gcc, is ``first_build_s``);
- reset: median and maximum milliseconds of ``reset(rng)`` of one built instance, resets 2 to
  ``--resets`` (the first may touch memory for the first time).

Prints a table and writes ``results/benchmarks/bench_reset.json`` (``--out PATH``; the committed
``benchmarks/results/bench_reset.json`` only with ``--record``). Timings on a shared machine
are noisy; the medians are what to read.

    python benchmarks/bench_reset.py [--builds 5] [--resets 50] [--quick]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.simulate import controller_rng, make_problem
from nmpcbench.plugins.registry import create_controller, create_estimator, create_plant

CONTROLLERS = [
    ("cacc", {}), ("cacc", {"variant": "robust"}),
    ("cacc", {"inner_loop": "numpy"}), ("cacc", {"variant": "robust", "inner_loop": "numpy"}),
    ("nmpc", {}), ("nmpc", {"estimator": "ukf"}), ("nmpc", {"estimator": "pf"}),
    ("mppi", {}), ("pfmpc", {}), ("pid", {}), ("lqr", {}),
]
ESTIMATORS = [("ekf", {}), ("ukf", {}), ("pf", {}), ("true", {})]
#: (plant, case, the controllers and estimators timed there)
CASES = [
    ("cstr", "6.5min", CONTROLLERS, ESTIMATORS),
    ("cart_spring", "16s", [("cacc", {"variant": "robust"}), ("nmpc", {"estimator": "pf"}),
                            ("pfmpc", {}), ("lqr", {})], [("pf", {})]),
    ("quadrotor", "case1", [("cacc", {}), ("nmpc", {}), ("mppi", {}), ("pid", {})],
     [("true", {})]),
    ("quadrotor", "case2", [("cacc", {"variant": "robust"}), ("nmpc", {}),
                            ("mppi", {"stabilizer": True}), ("pfmpc", {})],
     [("ekf", {}), ("ukf", {}), ("pf", {})]),
]


def time_one(make, problem, builds: int, resets: int) -> dict:
    """Build times (s) of fresh instances and reset times (ms) of one of them."""
    t0 = time.perf_counter()
    obj = make()
    obj.build(problem)  # compiles what is not in the library cache yet
    first = time.perf_counter() - t0
    build_s = []
    for _ in range(builds):
        obj = make()
        t0 = time.perf_counter()
        obj.build(problem)
        build_s.append(time.perf_counter() - t0)
    reset_ms = []
    for seed in range(resets):
        rng = controller_rng(seed)
        t0 = time.perf_counter()
        obj.reset(rng)
        reset_ms.append((time.perf_counter() - t0) * 1e3)
    after = np.array(reset_ms[1:])
    return {"first_build_s": first, "build_median_s": float(np.median(build_s)),
            "reset_first_ms": reset_ms[0], "reset_median_ms": float(np.median(after)),
            "reset_max_ms": float(after.max()), "reset_p95_ms": float(np.percentile(after, 95))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--builds", type=int, default=5)
    ap.add_argument("--resets", type=int, default=50)
    ap.add_argument("--quick", action="store_true", help="CSTR only, fewer repetitions")
    add_output_args(ap, "bench_reset.json")
    args = ap.parse_args()
    builds, resets = (2, 10) if args.quick else (args.builds, args.resets)
    rows = []
    print(f"{'plant':22s} {'what':50s} {'build s':>8s} {'reset ms':>9s} {'max ms':>8s}")
    for name, case, controllers, estimators in CASES[:1] if args.quick else CASES:
        problem = make_problem(create_plant(name, case))
        todo = [("controller", n, p) for n, p in controllers] + [
            ("estimator", n, p) for n, p in estimators]
        for kind, n, params in todo:
            maker = create_controller if kind == "controller" else create_estimator
            res = time_one(lambda maker=maker, n=n, params=params: maker(n, params), problem,
                           builds, resets)
            label = f"{kind} {n} {json.dumps(params, sort_keys=True) if params else ''}"
            rows.append({"plant": name, "case": case, "kind": kind, "name": n,
                         "params": params, **res})
            flag = "  > 1 ms" if res["reset_median_ms"] > 1.0 else ""
            print(f"{name + ' ' + case:22s} {label:50s} {res['build_median_s']:8.4f} "
                  f"{res['reset_median_ms']:9.4f} {res['reset_max_ms']:8.4f}{flag}", flush=True)
    over = [r for r in rows if r["reset_median_ms"] > 1.0]
    print(f"resets above 1 ms (median): {len(over)} of {len(rows)}")
    write_results(output_path(args), {
        "benchmark": "bench_reset", "machine": platform.platform(),
        "python": platform.python_version(), "builds": builds, "resets": resets,
        "rows": rows})


if __name__ == "__main__":
    main()
