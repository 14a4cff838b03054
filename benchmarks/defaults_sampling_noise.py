"""MPPI's and PF-MPC's sampling noise on the three test-only plants (``tests/plants_testonly.py``:
the oscillator, the inverted pendulum and the hot process), on held-out seeds 10000..: the
measurement a change of their defaults (MPPI ``sigma`` 0.1, PF-MPC ``sigma_v`` 0.02, both
fractions of the input range) would rest on.

    python benchmarks/defaults_sampling_noise.py [--seeds 5] [--out PATH | --record]

Per plant: NMPC+EKF's defaults as the reference, then MPPI ``sigma`` and PF-MPC ``sigma_v``
swept, every other parameter at its default (its default estimator). Per cell: successes,
and over the last quarter of each run the controlled variable's error bias (|mean|) and
jitter (std) in units of the success band (medians over the runs; a diverged run counts in
the successes only). The JSON ``defaults_sampling_noise.json`` goes to the committed
``benchmarks/results/`` only with ``--record``. No default is changed by this script.

Measured (5 seeds 10000-10004, loaded 2-core machine), successes of 5 for MPPI sigma 0.1
(default) / 0.03 / 0.01 and PF-MPC sigma_v 0.02 (default) / 0.005 / 0.002; NMPC+EKF 5/5 on
each plant:

- oscillator: MPPI 5 / 2 / 0, PF-MPC 1 / 5 / 0;
- inverted pendulum: MPPI 3 / 0 / 0, PF-MPC 0 / 0 / 0 (in each 0-of-5 cell every run diverged);
- hot process: MPPI 0 / 3 / 3, PF-MPC 0 / 0 / 0.

No value is best on all three: a smaller MPPI sigma wins the hot process (0 -> 3) and loses
the oscillator (5 -> 2) and the pendulum (3 -> 0); PF-MPC's 0.005 wins the oscillator only.
So the defaults stay: a plant-independent sampling noise that meets the >= 80 % goal on
these plants does not exist in this sweep. (What does: the ancillary LQR law and its sample,
the defaults since, on plants without a paper row: ``benchmarks/defaults_sampling_adaptive.py``;
this script's cells now run with those defaults, so its recorded JSON is the plain algorithms'.)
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
from plants_testonly import hot_process, inverted_pendulum, oscillator  # (test-only plants)

SEED0 = 10_000
PLANTS = {"oscillator": oscillator, "inverted pendulum": inverted_pendulum,
          "hot process": hot_process}
CELLS = ([("nmpc", {})] + [("mppi", {"sigma": s}) for s in (0.1, 0.03, 0.01)]
         + [("pfmpc", {"sigma_v": s}) for s in (0.02, 0.005, 0.002)])


def measure(plant, name: str, params: dict, seeds: range) -> dict[str, float]:
    """Successes and the median bias / jitter (band widths) over the last quarter."""
    loop = ClosedLoop(plant, create_controller(name, params))
    i = int(plant.reference.indices[0])
    band = float(plant.success_band[0])
    succ, bias, jit = 0, [], []
    for seed in seeds:
        run = loop.run(seed)
        succ += classify(run, plant) == "success"
        if run.status != "ok":
            continue
        n = run.n_steps
        e = (run.r[int(0.75 * n):n, 0] - run.x[int(0.75 * n):n, i]) / band
        bias.append(abs(float(np.mean(e))))
        jit.append(float(np.std(e)))
    return {"success": succ, "runs": len(seeds), "bias": _median(bias),
            "jitter": _median(jit)}


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    add_output_args(ap, "defaults_sampling_noise.json")
    a = ap.parse_args()
    seeds = range(SEED0, SEED0 + a.seeds)
    rows = []
    for plant_name, make in PLANTS.items():
        plant = make()
        for name, params in CELLS:
            m = measure(plant, name, params, seeds)
            rows.append({"plant": plant_name, "controller": name, "params": params, **m})
            print(f"{plant_name:18s} {name:6s} {params!s:18s} {m['success']}/{a.seeds}  "
                  f"bias {m['bias']:.3g}  jitter {m['jitter']:.3g}", flush=True)
    write_results(output_path(a), {"seeds": list(seeds), "rows": rows,
                                   "note": "measured on a shared, loaded 2-core machine"},
                  default=float)


if __name__ == "__main__":
    main()
