"""What a run's scenario costs: model mismatch (a true plant built per run) and disturbances
(the true step with disturbance inputs), beside the nominal run of the same built loop.

Per plant (CSTR 6.5 min, cart and spring 16 s) and controller (PID+EKF, NMPC+EKF), the same
ClosedLoop runs seeds nominal, with a fresh random draw of the true parameters (the plant module
builds the true plant, the loop binds its interpreted step), and with disturbances on its own
plant, interleaved; the median wall time of each kind and of building one true plant alone.
The machine is shared: compare the rows of one run with each other, not across runs.

    python benchmarks/bench_scenario.py [--out PATH | --record]

Prints the rows and writes ``results/benchmarks/bench_scenario.json`` (``--out PATH``; the
committed ``benchmarks/results/bench_scenario.json`` only with ``--record``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core import mismatch
from nmpcbench.core.disturbance import Disturbance
from nmpcbench.core.mismatch import ParameterLaw
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = {
    ("cstr", "6.5min"): ({"k0": ParameterLaw(rel_std=0.03), "hA": ParameterLaw(rel_std=0.03)},
                         [Disturbance("pulse", "state", 1, time=2.0, end=2.5, value=60.0),
                          Disturbance("noise", "input", 0, std=0.2, correlation=0.9)]),
    ("cart_spring", "16s"): ({"K0": ParameterLaw(rel_std=0.1), "M": ParameterLaw(rel_std=0.1)},
                             [Disturbance("pulse", "input", 0, time=2.0, end=2.4, value=2.0)]),
}
CONTROLLERS = {"PID+EKF": ("pid", {"estimator": "ekf"}), "NMPC+EKF": ("nmpc", {"estimator":
                                                                              "ekf"})}
REPEATS = 15


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_output_args(ap, "bench_scenario.json")
    args = ap.parse_args()
    rows = []
    for (name, case), (laws, dist) in CASES.items():
        plant = create_plant(name, case)
        for label, (cname, params) in CONTROLLERS.items():
            loop = ClosedLoop(plant, create_controller(cname, params))
            loop.run(0)
            times: dict[str, list[float]] = {"nominal": [], "mismatch": [], "disturbed": [],
                                             "true plant build": []}
            for seed in range(1, REPEATS + 1):  # interleaved
                t0 = time.perf_counter()
                loop.run(seed)
                times["nominal"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                drawn = mismatch.draw(laws, plant.params, seed)
                true = create_plant(name, case, **drawn)
                times["true plant build"].append(time.perf_counter() - t0)
                loop.run(seed, true_plant=true)
                times["mismatch"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                loop.run(seed, disturbances=dist)
                times["disturbed"].append(time.perf_counter() - t0)
            row = {"plant": name, "case": case, "controller": label, "steps": loop.problem.n_steps,
                   **{f"{k} median ms": float(np.median(v) * 1e3) for k, v in times.items()}}
            print(json.dumps(row), flush=True)
            rows.append(row)
    write_results(output_path(args), {"note": "shared 2-core machine; medians of "
                                       f"{REPEATS} interleaved repeats", "rows": rows})


if __name__ == "__main__":
    main()
