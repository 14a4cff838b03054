"""Why MPPI, PF-MPC and CACC fail with their defaults on the test-only hot process
(``tests/plants_testonly.py``), where NMPC+EKF succeeds: measured, on held-out seeds 10000..

    python benchmarks/defaults_why_hot_process.py [--seeds 5] [--out PATH | --record]

Per controller, with its default estimator and fed the true state: successes, and over the
last quarter of each run the temperature error's bias (|mean|) and jitter (std) in units of
the success band (2 K), the share of steps with the input within 2 kW of a bound, and the
estimate's RMSE (medians over the runs). Then the sampling noise swept (MPPI ``sigma``,
PF-MPC ``sigma_v``). The JSON ``defaults_why_hot_process.json`` goes to the committed
``benchmarks/results/`` only with ``--record``.

Measured (5 seeds, loaded 2-core machine): NMPC 5/5 (bias 0.16, jitter 0.20); MPPI, PF-MPC,
CACC robust and paper 0/5 with the EKF's estimate as good as NMPC's (T 0.37 K, q 0.59 kW)
and 0/5 again fed the true state: not the estimate. None saturates (0 %). Their error
jitters by 0.6-2.8 band widths (bias 0.2-2.0): the sampled inputs move the unstable
temperature. MPPI with sigma 0.1 -> 0.03 (of the input range): 0/5 -> 3/5, jitter 0.61 ->
0.30; PF-MPC with sigma_v 0.02 -> 0.005 or 0.002 stays 0/5 (jitter 2.8 -> 1.7, 1.2). The
defaults are unchanged: one test-only plant is no ground for a rule.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller

sys.path.insert(0, str(Path(__file__).parent.parent / "tests"))
from plants_testonly import hot_process  # (test-only plant, never shipped)

SEED0, SET_POINT, BAND = 10000, 1020.0, 2.0
ROWS = [("nmpc", "nmpc", {}), ("mppi", "mppi", {}), ("pfmpc", "pfmpc", {}),
        ("cacc/robust", "cacc", {"variant": "robust"}),
        ("cacc/paper", "cacc", {"variant": "paper"})]
SWEEPS = [("mppi", "sigma", (0.1, 0.03, 0.01)), ("pfmpc", "sigma_v", (0.02, 0.005, 0.002))]


def measure(plant, name: str, params: dict, seeds: range) -> dict[str, float]:
    loop = ClosedLoop(plant, create_controller(name, params))
    succ, bias, jit, sat, rmse_t, rmse_q = 0, [], [], [], [], []
    lo, hi = float(plant.u_min[0]), float(plant.u_max[0])
    for seed in seeds:
        run = loop.run(seed)
        succ += classify(run, plant) == "success"
        n = run.diverged_at or run.n_steps
        x, u, xh = run.x[:n], run.u[:n], run.x_hat[:n]
        e = SET_POINT - x[int(0.75 * n):, 0]
        bias.append(abs(e.mean()) / BAND)
        jit.append(e.std() / BAND)
        sat.append(float(np.mean((u <= lo + 2.0) | (u >= hi - 2.0))))
        rmse_t.append(float(np.sqrt(np.mean((xh[:, 0] - x[:, 0]) ** 2))))
        rmse_q.append(float(np.sqrt(np.mean((xh[:, 1] - x[:, 1]) ** 2))))
    med = np.median
    return {"success": succ, "bias": med(bias), "jitter": med(jit), "sat": med(sat),
            "rmse_T": med(rmse_t), "rmse_q": med(rmse_q)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    add_output_args(ap, "defaults_why_hot_process.json")
    a = ap.parse_args()
    plant, seeds = hot_process(), range(SEED0, SEED0 + a.seeds)
    out: dict = {"seeds": list(seeds), "rows": [], "sweeps": []}
    for est in ("default", "true"):
        for label, name, params in ROWS:
            p = dict(params, **({"estimator": "true"} if est == "true" else {}))
            m = measure(plant, name, p, seeds)
            out["rows"].append({"estimator": est, "controller": label, **m})
            print(f"{est:7s} {label:12s} {m['success']}/{a.seeds}  bias {m['bias']:.3g}  "
                  f"jitter {m['jitter']:.3g}  sat {100 * m['sat']:.0f} %  RMSE T "
                  f"{m['rmse_T']:.3g} K, q {m['rmse_q']:.3g} kW", flush=True)
    for name, key, values in SWEEPS:
        for value in values:
            m = measure(plant, name, {key: value}, seeds)
            out["sweeps"].append({"controller": name, key: value, **m})
            print(f"{name} {key} = {value}: {m['success']}/{a.seeds}  bias {m['bias']:.3g}  "
                  f"jitter {m['jitter']:.3g}", flush=True)
    write_results(output_path(a), out, default=float)


if __name__ == "__main__":
    main()
