"""Step time of CACC (median, p95 per control step) and its scaling in N and T_p.

Usage: ``python benchmarks/bench_cacc.py [--out PATH | --record] [--quick]
[--inner-loop numpy|fused|both]``

Measured with ``simulate`` (each ``controller.step`` is timed by the simulator), on the
Table 2 parameters of each problem, for both variants and the chosen inner loops
(``Config.inner_loop``; ``both`` = A/B interleaved: for every seed the loops run one after the
other, alternating which goes first, so load changes on a shared machine hit both alike), plus
the scaling of the CSTR step with the number of ants N in {10, 20, 40, 80, 160} and the horizon
T_p in {5, 10, 20}, the cost of one batched rollout call through the three evaluation paths,
and the build time of the controllers (first build with an empty code-generation cache, then
from the cache). Timings on a shared machine are inflated by its load: every configuration is
repeated over several seeds and the median is reported. Targets (real time with margin): CSTR
and cart <= 0.5 ms, quadrotor case 1 <= 2 ms.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.compute.rollout import Rollout
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = [("cstr", "6.5min"), ("cart_spring", "16s"), ("quadrotor", "case1"),
         ("quadrotor", "case2")]


def step_times(plant, params: dict, seeds: range, duration: float | None = None,
               loops: tuple[str, ...] = ("fused",)) -> dict[str, np.ndarray]:
    """Step times (ms) per inner loop, the loops interleaved seed by seed."""
    times: dict[str, list] = {il: [] for il in loops}
    for i, seed in enumerate(seeds):
        for il in loops if i % 2 == 0 else loops[::-1]:
            run = simulate(plant, create_controller("cacc", params | {"inner_loop": il}), seed,
                           duration=duration)
            times[il].append(run.step_time[np.isfinite(run.step_time)][1:])  # k = 0 initializes
    return {il: np.concatenate(t) * 1e3 for il, t in times.items()}


def build_times(loops: tuple[str, ...]) -> dict:
    """Seconds to build each Table 2 controller: empty code-generation cache, then
    cached (the second build of the same Function loads the library)."""
    out = {}
    old = os.environ.get("NMPCBENCH_CACHE_DIR")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["NMPCBENCH_CACHE_DIR"] = tmp
        try:
            for name, case in CASES:
                plant = create_plant(name, case)
                for variant in ("paper", "robust"):
                    for il in loops:
                        row = {}
                        for attempt in ("first_s", "cached_s"):
                            t0 = time.perf_counter()
                            simulate(plant, create_controller("cacc", {"variant": variant,
                                                                       "inner_loop": il}),
                                     0, duration=plant.dt)
                            row[attempt] = time.perf_counter() - t0
                        out[f"{plant.problem_id}/{variant}/{il}"] = row
        finally:
            if old is None:
                os.environ.pop("NMPCBENCH_CACHE_DIR", None)
            else:
                os.environ["NMPCBENCH_CACHE_DIR"] = old
    return out


def summary(ms: np.ndarray) -> dict:
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "n_steps": int(ms.size)}


def rollout_calls(repeat: int) -> dict:
    """One 20-ant, 10-step CSTR rollout with its cost: plain call, buffer, compiled buffer."""
    model = create_plant("cstr", "6.5min").discretize()
    ro = Rollout(model, 10, 20, path="interpreted")
    rng = np.random.default_rng(0)
    x0 = np.c_[rng.uniform(0.05, 0.15, 20), rng.uniform(440, 450, 20)]
    U = rng.uniform(95, 105, (20, 10, 1))
    out = {}

    def clock(fn) -> float:
        fn()
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        return (time.perf_counter() - t0) / repeat * 1e6

    out["plain_call_us"] = clock(lambda: ro(x0=x0, U=U, u_prev=[100.0], y=[449.0]))
    for path in ("interpreted", "compiled"):
        b = ro.bind(path)
        b.x0[...], b.U[...] = x0, U
        out[f"buffer_{b.path}_us"] = clock(b)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_output_args(ap, "bench_cacc.json")
    ap.add_argument("--quick", action="store_true", help="fewer seeds and steps (smoke test)")
    ap.add_argument("--inner-loop", default="both", choices=("numpy", "fused", "both"))
    args = ap.parse_args()
    loops = ("numpy", "fused") if args.inner_loop == "both" else (args.inner_loop,)
    seeds = range(2 if args.quick else 6)
    res: dict = {"machine": platform.processor() or platform.machine(),
                 "python": platform.python_version(), "inner_loops": list(loops),
                 "targets_ms": {"cstr": 0.5, "cart_spring": 0.5, "quadrotor_case1": 2.0}}
    res["rollout_call"] = rollout_calls(200 if args.quick else 5000)
    res["build_s"] = build_times(loops)
    res["table2"] = {}
    print("CACC step time at the Table 2 parameters (ms per control step), loops interleaved")
    print(f"{'problem':18s} {'variant':8s} {'loop':6s} {'median':>8s} {'p95':>8s} {'path':>12s}"
          f" {'build s (first/cached)':>24s}")
    for name, case in CASES:
        plant = create_plant(name, case)
        for variant in ("paper", "robust"):
            ms = step_times(plant, {"variant": variant}, seeds,
                            duration=plant.duration / (4 if args.quick else 1), loops=loops)
            for il in loops:
                ctrl = create_controller("cacc", {"variant": variant, "inner_loop": il})
                simulate(plant, ctrl, 0, duration=plant.dt)
                build = res["build_s"][f"{plant.problem_id}/{variant}/{il}"]
                row = summary(ms[il]) | {"eval_path": ctrl.eval_path} | build
                res["table2"][f"{plant.problem_id}/{variant}/{il}"] = row
                print(f"{plant.problem_id:18s} {variant:8s} {il:6s} {row['median_ms']:8.3f} "
                      f"{row['p95_ms']:8.3f} {ctrl.eval_path:>12s} "
                      f"{build['first_s']:15.2f}/{build['cached_s']:.2f}")
    plant = create_plant("cstr", "6.5min")
    res["scaling"] = []
    print(f"\nCSTR scaling (paper variant, l_max = 10): median / p95 ms per step, loops "
          f"{'/'.join(loops)}")
    print(f"{'N':>5s} {'loop':6s} " + " ".join(f"{'Tp=' + str(t):>15s}" for t in (5, 10, 20)))
    for N in (10, 20, 40, 80, 160):
        cells: dict[str, list] = {il: [] for il in loops}
        for Tp in (5, 10, 20):
            ms = step_times(plant, {"N": N, "T_p": Tp}, range(2 if args.quick else 3),
                            duration=1.0 if args.quick else 2.0, loops=loops)
            for il in loops:
                row = summary(ms[il]) | {"N": N, "T_p": Tp, "inner_loop": il}
                res["scaling"].append(row)
                cells[il].append(f"{row['median_ms']:7.3f}/{row['p95_ms']:7.3f}")
        for il in loops:
            print(f"{N:5d} {il:6s} " + " ".join(f"{c:>15s}" for c in cells[il]))
    print("\nOne 20 x 10 CSTR rollout call (us): " + ", ".join(
        f"{k} {v:.1f}" for k, v in res["rollout_call"].items()))
    write_results(output_path(args), res, indent=2)


if __name__ == "__main__":
    main()
