"""Which controllers succeed on the new plants with their default parameters (and with the
settings the plant docstrings recommend). Prints a table and writes JSON.

    python benchmarks/new_plants_defaults.py [--seeds 5]
                                             [--out PATH | --record]

For each plant case and controller: the outcome of runs with seeds 0..seeds-1 (success and each
failure kind, ``error`` with the message where the controller could not be built or raised),
the median tail error per controlled variable in success bands (max over the last quarter of
the run, the success test's quantity) and the wall time per run. Timing is noisy on a shared
machine.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.outcome import classify, plateau_errors
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant

HERE = Path(__file__).parent
CASES = [("cart_pole", "stabilize"), ("cart_pole", "swingup"), ("van_de_vusse", "setpoint"),
         ("quadruple_tank", "minphase"), ("quadruple_tank", "nonminphase"),
         ("bioreactor", "setpoint"), ("bioreactor", "unstable")]
DEFAULTS = [(name, {}) for name in ("nmpc", "lqr", "pid", "mppi", "pfmpc", "cacc")]
#: the horizons the plant docstrings recommend where the default (10 steps) is too short
RECOMMENDED = {("cart_pole", "stabilize"): [("nmpc", {"horizon": 50})],
               ("cart_pole", "swingup"): [("nmpc", {"horizon": 75})],
               ("quadruple_tank", "nonminphase"): [("nmpc", {"horizon": 80})]}


def run_cell(plant, name: str, params: dict, seeds: int) -> dict:
    outcomes, tails, times, message = Counter(), [], [], ""
    for seed in range(seeds):
        t0 = time.perf_counter()
        try:
            run = simulate(plant, create_controller(name, params), seed)
        except Exception as exc:  # a controller that cannot be built on this plant
            outcomes["error"] += 1
            message = f"{type(exc).__name__}: {exc}"
            continue
        times.append(time.perf_counter() - t0)
        outcomes[classify(run, plant)] += 1
        err = plateau_errors(run, plant)[-1] / np.asarray(plant.success_band)
        tails.append(err.tolist())
    return {"controller": name, "params": params, "outcomes": dict(outcomes),
            "median_tail_in_bands": (np.median(tails, axis=0).tolist() if tails else None),
            "seconds_per_run": float(np.median(times)) if times else None, "message": message}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    add_output_args(ap, "new_plants_defaults.json")
    args = ap.parse_args()
    rows = []
    for plant_name, case in CASES:
        plant = create_plant(plant_name, case)
        for name, params in DEFAULTS + RECOMMENDED.get((plant_name, case), []):
            cell = run_cell(plant, name, params, args.seeds)
            cell.update(plant=plant_name, case=case)
            rows.append(cell)
            tail = cell["median_tail_in_bands"]
            print(f"{plant_name:15s} {case:12s} {name:6s} {json.dumps(params):18s} "
                  f"{json.dumps(cell['outcomes']):40s} "
                  f"tail {np.round(tail, 2).tolist() if tail else '-'} "
                  f"{cell['seconds_per_run'] or 0:.2f} s  {cell['message'][:60]}", flush=True)
    out = {"seeds": args.seeds, "machine": platform.platform(), "rows": rows}
    write_results(output_path(args), out)


if __name__ == "__main__":
    main()
