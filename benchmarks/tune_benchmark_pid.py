"""PID gains for studies/benchmarks.toml: minimum mean ISE per plant case, searched per loop.

The PID's default gains are rows of tables for the paper's problems (controllers/data); the four
newer plants have none, so the benchmark study gives the gains found here. Per loop the sign
and the log10 magnitudes of Kp, Ki, Kd are searched by scipy's differential evolution (the sign
as a number in [-1, 1]: the loops of these plants have steady-state gains of either sign), on
seeds that no shipped study evaluates (10000-10002), with the EKF feeding the unmeasured states
as in the study. A run that diverges or ends in a failure costs a penalty. The cart-pole has
one input for two controlled states, which a multi-loop PID cannot pair: it has no row.

    python benchmarks/tune_benchmark_pid.py [--out PATH | --record]  # prints gains, writes JSON

Results (gains, mean ISE, evaluations, time): ``results/benchmarks/tune_benchmark_pid.json``
(``--out PATH``; the committed ``benchmarks/results/tune_benchmark_pid.json`` only with
``--record``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from _results import add_output_args, output_path, write_results
from scipy.optimize import differential_evolution

from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = [("van_de_vusse", "setpoint"), ("quadruple_tank", "minphase"),
         ("quadruple_tank", "nonminphase"), ("bioreactor", "setpoint"),
         ("bioreactor", "unstable")]
SEEDS = (10000, 10001, 10002)
LOG_RANGE = {"kp": (-4.0, 3.0), "ki": (-4.0, 3.0), "kd": (-5.0, 2.0)}
PENALTY = 1e6


def gains(z: np.ndarray, loops: int) -> dict[str, list[float]]:
    """Search vector -> per-loop gains (sign, then log10 kp, ki, kd per loop)."""
    z = z.reshape(loops, 4)
    sign = np.where(z[:, 0] >= 0, 1.0, -1.0)
    return {k: (sign * 10.0 ** z[:, 1 + i]).tolist() for i, k in enumerate(LOG_RANGE)}


def tune(name: str, case: str, maxiter: int = 20, popsize: int = 10) -> dict:
    plant = create_plant(name, case)
    loops = plant.nu
    bounds = [(-1.0, 1.0), *LOG_RANGE.values()] * loops

    def cost(z: np.ndarray) -> float:
        g = gains(z, loops)
        try:
            loop = ClosedLoop(plant, create_controller("pid", {**g, "estimator": "ekf"}))
            total = 0.0
            for seed in SEEDS:
                run = loop.run(seed)
                ise = evaluate(run, "sum")["ISE"]
                ok = classify(run, plant) not in ("diverged", "constraint")
                total += ise if ok and np.isfinite(ise) else PENALTY
        except Exception:  # a gain set the controller refuses: as bad as a divergence
            return PENALTY * len(SEEDS)
        return total / len(SEEDS)

    t0 = time.perf_counter()
    res = differential_evolution(cost, bounds, maxiter=maxiter, popsize=popsize, seed=0,
                                 polish=False, tol=1e-3)
    return {"plant": name, "case": case, "gains": gains(res.x, loops),
            "mean_ISE": float(res.fun), "evaluations": int(res.nfev), "seeds": list(SEEDS),
            "seconds": time.perf_counter() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_output_args(ap, "tune_benchmark_pid.json")
    args = ap.parse_args()
    out = []
    for name, case in CASES:
        row = tune(name, case)
        print(json.dumps(row), flush=True)
        out.append(row)
    write_results(output_path(args), {"method": __doc__.split("\n\n")[1], "rows": out})


if __name__ == "__main__":
    main()
