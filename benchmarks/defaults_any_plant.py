"""Every controller with its default parameters on plants the project has never seen (the
test-only plants of ``tests/plants_testonly.py``) and on the shipped newer plants: success
counts on held-out seeds 10000.., so a default that fails on a new plant shows.

    python benchmarks/defaults_any_plant.py [--seeds 5] [--seed0 10000]
                                     [--plants oscillator,cart_pole:stabilize]
                                     [--controllers nmpc,lqr] [--testonly] [--name N] [--record]

Per plant case and controller: successes out of the runs, the failure kinds (``error`` where
the controller could not be built), the median fraction of steps with an input at a bound
(``sat``), and ``vs NMPC``: successes among the seeds in which NMPC+EKF succeeded (the goal is
>= 80 % of them). ``cacc/...`` rows are the variants with their defaults; ``cacc/.../colony``
forces the colony's own estimate (``estimator = "colony"``), to measure both sides of the
default's filter fallback; ``cacc/.../old`` pins the variant's defaults of before the
plant-adapted ones (:func:`old_cacc`), beside the new in the same run. Seeds start at
``--seed0`` (10000), outside every study's evaluation seeds.
The JSON ``defaults_any_plant_NAME.json`` (``--name``) goes to the committed
``benchmarks/results/`` only with ``--record`` (else ``--out`` or ``results/benchmarks/``).

Recorded (``before_*``: main's code at b25c1e1 with the test-only plants, commit 9b9487b;
``after_*``: this branch), ``--seeds 5 --testonly`` and ``--seeds 3 --plants
cart_pole:stabilize,van_de_vusse,quadruple_tank:minphase,bioreactor:setpoint,bioreactor:unstable``.
NMPC+EKF succeeds in 5/5 on every test-only plant. Successes before -> after:

==================  ==========  =================  ===========
controller          oscillator  inverted_pendulum  hot_process
==================  ==========  =================  ===========
pid                 5 -> 5      5 -> 5             5 -> 5
lqr                 0 -> 5      5 -> 4             5 -> 5
mppi                5 -> 5      3 -> 3             0 -> 0
pfmpc               1 -> 1      0 -> 0             0 -> 0
cacc/paper          0 -> 3      0 -> 4             0 -> 0
cacc/minimal        0 -> 4      0 -> 4             0 -> 0
cacc/robust         1 -> 5      0 -> 5             0 -> 0
cacc/robust_blocked 1 -> 5      0 -> 5             3 -> 4
==================  ==========  =================  ===========

LQR's input saturated in 98 % of the oscillator's steps before (median), 10 % after; the
``cacc/.../colony`` rows (the colony's own estimate, unchanged) stay at 0-1 of 5. On the shipped
newer plants the outcomes are unchanged except CACC: paper and minimal variants on the
bioreactor 0/3 -> 3/3 (setpoint) and 0/3 -> 3/3, 2/3 (unstable), robust_blocked 0/3 -> 1/3 on
the quadruple tank and 2/3 -> 3/3 on the unstable bioreactor.

The CACC defaults adapted to the plant (``controllers/cacc/defaults.py``: the walk's std from
the linearization's step response, T_c = "auto" for every variant, l_max 20, T_p 40 where the
plant integrates, no prediction noise where the noise alone spreads the state over half a band)
were chosen on seeds 10000-10004 and evaluated, old beside new, on other seeds
(``cacc_eval_*``: ``--seed0 20000 --seeds 5 --testonly`` and ``--seed0 20000 --seeds 3 --plants
cart_pole:stabilize,van_de_vusse,quadruple_tank:minphase,bioreactor:setpoint,bioreactor:unstable``,
``--controllers`` the four variants and their ``/old`` rows). Successes where NMPC+EKF succeeds
(in every run), paper / minimal / robust / robust_blocked, old -> new: oscillator 4/5/5/5 ->
5/5/5/5 of 5, inverted pendulum 1/2/5/5 -> 4/5/5/5 of 5, hot process 0/0/0/3 -> 5/5/5/5 of 5;
cart-pole stabilize 0/0/0/0 -> 3/3/3/3 of 3, Van de Vusse 0/0/0/0 -> 0/2/2/2, quadruple tank
(minimum phase) 0/0/0/0 -> 3/3/3/3, bioreactor setpoint and unstable 2/3/3/3 -> 3/3/3/3 each.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_text

from nmpcbench.controllers.cacc.config import VARIANTS as CACC_VARIANTS
from nmpcbench.controllers.cacc.config import Config as CaccConfig
from nmpcbench.controllers.cacc.config import resolve
from nmpcbench.controllers.linearization import plant_horizon
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent / "tests"))
from plants_testonly import TESTONLY  # noqa: E402  (test-only plants, never shipped)

SEED0 = 10000
SHIPPED = [("cart_pole", "stabilize"), ("cart_pole", "swingup"), ("van_de_vusse", "setpoint"),
           ("quadruple_tank", "minphase"), ("quadruple_tank", "nonminphase"),
           ("bioreactor", "setpoint"), ("bioreactor", "unstable")]
VARIANTS = ("paper", "minimal", "robust", "robust_blocked")
CONTROLLERS: list[tuple[str, str, dict | str]] = (
    [("nmpc", "nmpc", {}), ("pid", "pid", {}), ("lqr", "lqr", {}), ("mppi", "mppi", {}),
     ("pfmpc", "pfmpc", {})]
    + [(f"cacc/{v}", "cacc", {"variant": v}) for v in VARIANTS]
    + [(f"cacc/{v}/colony", "cacc", {"variant": v, "estimator": "colony"})
       for v in ("minimal", "robust")]
    + [(f"cacc/{v}/old", "cacc", v) for v in VARIANTS])


def old_cacc(variant: str, plant) -> dict:
    """The CACC defaults on a plant without a Table 2 row before they were adapted to the plant
    (main at 212e7c3), as explicit parameters: T_p the plant horizon capped at 16 steps, N
    twice the search dimension of that horizon, sigma_v 5 % of the input range, l_max 10, the
    variant's own control horizon (every input free but in robust_blocked) and prediction
    noise."""
    T_p = min(plant_horizon(plant, plant.dt), 16)
    joint = resolve(CaccConfig(variant=variant), plant).mode == "joint"
    D = (plant.n if joint else 0) + T_p * plant.nu
    return {"variant": variant, "T_p": T_p, "N": int(np.clip(2 * D, 20, 100)), "l_max": 10,
            "sigma_v": tuple(float(v) for v in 0.05 * (plant.u_max - plant.u_min)),
            "T_c": "auto" if variant == "robust_blocked" else "full",
            "prediction_noise": bool(CACC_VARIANTS[variant]["prediction_noise"])}


def saturated_fraction(run, plant) -> float:
    """Fraction of the steps with some input at (within 1e-9 of the range of) a bound."""
    u = run.u[: run.diverged_at or run.n_steps]
    if u.size == 0:
        return float("nan")
    tol = 1e-9 * np.maximum(plant.u_max - plant.u_min, 1e-300)
    at = (u <= plant.u_min + tol) | (u >= plant.u_max - tol)
    return float(np.mean(np.any(at, axis=1)))


def run_cell(plant, name: str, params: dict, seeds: list[int]) -> dict:
    outcomes, per_seed, sats, message, extra = Counter(), {}, [], "", {}
    t0 = time.perf_counter()
    try:
        loop = ClosedLoop(plant, create_controller(name, params))
        desc = loop.controller.describe()
        extra = {k: desc[k] for k in ("estimator", "estimator_choice", "gains_used")
                 if k in desc}
    except Exception as exc:  # a controller that cannot be built on this plant
        return {"outcomes": {"error": len(seeds)}, "per_seed": dict.fromkeys(seeds, "error"),
                "sat": None, "message": f"{type(exc).__name__}: {exc}", "describe": {},
                "seconds": time.perf_counter() - t0}
    for seed in seeds:
        try:
            run = loop.run(seed)
            kind = classify(run, plant)
            sats.append(saturated_fraction(run, plant))
        except Exception as exc:
            kind, message = "error", f"{type(exc).__name__}: {exc}"
        outcomes[kind] += 1
        per_seed[seed] = kind
    return {"outcomes": dict(outcomes), "per_seed": per_seed,
            "sat": float(np.nanmedian(sats)) if sats else None, "message": message,
            "describe": {k: str(v) for k, v in extra.items()},
            "seconds": time.perf_counter() - t0}


def plants(selection: list[str] | None, testonly: bool):
    cases = [(name, None) for name in TESTONLY] + ([] if testonly else SHIPPED)
    for name, case in cases:
        label = name if case is None else f"{name}:{case}"
        if selection and label not in selection and name not in selection:
            continue
        yield label, (TESTONLY[name]() if case is None else create_plant(name, case))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seed0", type=int, default=SEED0, help="first seed (held-out: >= 10000)")
    ap.add_argument("--plants", default="", help="comma-separated names or name:case")
    ap.add_argument("--controllers", default="", help="comma-separated row labels")
    ap.add_argument("--testonly", action="store_true", help="the test-only plants only")
    ap.add_argument("--name", default="run", help="the JSON is defaults_any_plant_NAME.json")
    add_output_args(ap, "defaults_any_plant.json")
    args = ap.parse_args()
    seeds = list(range(args.seed0, args.seed0 + args.seeds))
    chosen = [c for c in args.controllers.split(",") if c]
    rows = []
    for label, plant in plants([p for p in args.plants.split(",") if p], args.testonly):
        nmpc_ok: set[int] | None = None
        for row, name, params in CONTROLLERS:
            if chosen and row not in chosen and row != "nmpc":
                continue
            if isinstance(params, str):  # a variant's old defaults, for this plant
                params = old_cacc(params, plant)
            cell = run_cell(plant, name, params, seeds)
            ok = {s for s, kind in cell["per_seed"].items() if kind == "success"}
            if row == "nmpc":
                nmpc_ok = ok
            vs = len(ok & nmpc_ok) if nmpc_ok is not None else None
            cell.update(plant=label, controller=row, params=params,
                        successes=len(ok), runs=len(seeds), nmpc_successes=len(nmpc_ok or ()),
                        successes_where_nmpc=vs)
            rows.append(cell)
            sat = "-" if cell["sat"] is None else f"{cell['sat']:.2f}"
            print(f"{label:26s} {row:22s} {len(ok):2d}/{len(seeds)}  vs NMPC "
                  f"{vs}/{len(nmpc_ok or ())}  sat {sat:5s} "
                  f"{json.dumps(cell['outcomes']):34s} {cell['seconds']:6.1f} s "
                  f"{json.dumps(cell['describe'])[:60]} {cell['message'][:70]}", flush=True)
    if True:  # --record: the committed benchmarks/results; else --out or results/benchmarks
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=HERE).stdout.strip()
        out = {"seeds": seeds, "commit": commit, "machine": platform.platform(), "rows": rows}
        path = output_path(args, f"defaults_any_plant_{args.name}.json")
        write_text(path, json.dumps(out, indent=1))
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
