"""The cost of a custom objective: tracking against van_de_vusse's ``economic`` objective, per
controller, interleaved in one process.

    python benchmarks/bench_objectives.py [--rounds 3] [--seeds 2] [--out PATH | --record]

Each round runs, for every controller (NMPC with the EKF: tracking with its Gauss-Newton
Hessian, economic with the exact Hessian it falls back to; MPPI and PF-MPC), the Van de Vusse
closed loop (``setpoint`` case, 0.5 h) on held-out seeds 10000.. with the tracking cost and
with the economic one, alternating, so both see the same machine load. Printed per controller
and objective: the median and p95 step time over all steps but each run's first, the mean
production of B, F/V cB in mol/(l h), the largest reactor temperature and, for NMPC, the mean
solver iterations per step and how often the IPOPT retry ran. The economic/tracking ratio of
the median step time is the number to quote; absolute times depend on the machine's load.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

CONTROLLERS = {"nmpc": {"stats": "always"}, "mppi": {}, "pfmpc": {}}
OBJECTIVES = ("tracking", "economic")


def run_once(name: str, objective: str, seed: int) -> dict[str, float]:
    plant = create_plant("van_de_vusse", None, "gaussian")
    ctrl = create_controller(name, {**CONTROLLERS[name], "objective": objective})
    run = ClosedLoop(plant, ctrl).run(seed=seed)
    times = np.asarray(run.step_time[1:]) * 1e3
    out = {"median_ms": float(np.median(times)), "p95_ms": float(np.percentile(times, 95)),
           "production": float(np.mean(run.u[:, 0] * run.x[1:, 1])),
           "T_max": float(np.max(run.x[:, 2])), "status_ok": float(run.status == "ok")}
    if name == "nmpc":
        out["iterations"] = float(np.mean([max(i.get("iter", 0), 0) for i in run.info]))
        out["retries"] = float(sum(i.get("source") == "ipopt_fallback" for i in run.info))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=2)
    add_output_args(ap, "bench_objectives.json")
    args = ap.parse_args()
    rows: dict[str, dict[str, list[dict[str, float]]]] = {
        n: {o: [] for o in OBJECTIVES} for n in CONTROLLERS}
    t0 = time.perf_counter()
    for r in range(args.rounds):
        for name in CONTROLLERS:
            order = OBJECTIVES if r % 2 == 0 else OBJECTIVES[::-1]
            for seed in range(10000, 10000 + args.seeds):
                for obj in order:
                    rows[name][obj].append(run_once(name, obj, seed))
    summary: dict[str, dict[str, dict[str, float]]] = {}
    for name, by_obj in rows.items():
        summary[name] = {}
        for obj, runs in by_obj.items():
            summary[name][obj] = {k: float(np.median([x[k] for x in runs])) for k in runs[0]}
        ratio = summary[name]["economic"]["median_ms"] / summary[name]["tracking"]["median_ms"]
        summary[name]["economic_over_tracking_median_time"] = {"ratio": ratio}
        for obj in OBJECTIVES:
            s = summary[name][obj]
            extra = (f", {s['iterations']:.2f} iterations/step, {s['retries']:.0f} retries"
                     if "iterations" in s else "")
            print(f"{name:6s} {obj:9s} step median {s['median_ms']:7.2f} ms, p95 "
                  f"{s['p95_ms']:7.2f} ms, production {s['production']:6.2f} mol/(l h), "
                  f"T max {s['T_max']:6.2f} C{extra}")
        print(f"{name:6s} economic / tracking median step time: {ratio:.2f}")
    path = output_path(args)
    write_results(path, {"rounds": args.rounds, "seeds": list(range(10000, 10000 + args.seeds)),
                         "machine": platform.machine(), "python": platform.python_version(),
                         "wall_s": time.perf_counter() - t0, "summary": summary})


if __name__ == "__main__":
    main()
