"""MPPI's and PF-MPC's defaults, old against new, on the three test-only plants
(``tests/plants_testonly.py``) and the shipped cases (``studies/benchmarks.toml``'s seven, the
quick study's two): successes among the runs in which NMPC+EKF succeeds (the goal of a default:
>= 80 % of those), with the old defaults spelled out so the comparison survives the change.

    python benchmarks/defaults_sampling_adaptive.py [--first-seed 20000] [--seeds 10]
        [--shipped-seeds 3] [--cells old,new] [--plants oscillator,cstr:6.5min]
        [--workers 2] [--out PATH | --record]

Cells (``CELLS``): ``mppi/old`` (no feedback, no law sample: the defaults before this script),
``mppi/new`` (the defaults now), the single ingredients, and the PF-MPC pair. Every other
parameter is the controller's default, with its default estimator; NMPC+EKF with its defaults
is each plant's reference. Per cell: successes, outcome kinds, ``vs NMPC`` (successes among
NMPC's), and over the last quarter of the ok runs the controlled variable's error bias (|mean|)
and jitter (std) in success bands (medians; first controlled variable).

Settings were chosen on held-out seeds 10000-10009 (test-only plants) and 10000-10002 (shipped)
(``--first-seed 10000 --cells`` with the single ingredients: the law without its sample was
worse than nothing on the test-only plants, e.g. MPPI 6/10, 3/10, 1/10; the law sample without
the law reached 2/10 on the hot process; ``adapt`` added nothing to the law and alone reached
5/10 there; PF-MPC from the state particles 0/10 on the hot process, from x_hat 10/10 but 0/3 on
the cart-pole). The evaluation in ``benchmarks/results/defaults_sampling_adaptive.json`` is on
a different range, recorded with

    python benchmarks/defaults_sampling_adaptive.py --first-seed 20000 --seeds 10
        --shipped-seeds 3 --plants oscillator,inverted_pendulum,hot_process,cart_pole:stabilize,
        cart_pole:swingup,van_de_vusse:setpoint,quadruple_tank:minphase,bioreactor:setpoint,
        bioreactor:unstable,cstr:6.5min,cart_spring:16s --record

(the quadruple tank's non-minimum-phase case is left out: NMPC took 729 s for its 3 runs on
the loaded machine and failed them at its default horizon; on seeds 10000-10002 MPPI went
0/3 -> 3/3 there). Successes among NMPC+EKF's, old -> new (loaded 2-core machine):

=========================  ======  ===============  ===============
plant (NMPC successes)     runs    MPPI             PF-MPC
=========================  ======  ===============  ===============
oscillator (10)            10      9 -> 10          2 -> 10
inverted pendulum (10)     10      6 -> 10          0 -> 10
hot process (10)           10      0 -> 10          0 -> 10
cart-pole stabilize (3)    3       0 -> 1           0 -> 0
Van de Vusse (3)           3       3 -> 3           0 -> 3
quadruple tank min (3)     3       0 -> 3           0 -> 3
bioreactor set point (3)   3       3 -> 3           2 -> 3
bioreactor unstable (3)    3       3 -> 3           3 -> 3
CSTR 6.5 min (3)           3       3 -> 3           3 -> 3   (paper plant: unchanged)
cart and spring 16 s (1)   3       0 -> 0           0 -> 0   (paper plant: unchanged)
cart-pole swing-up (0)     3       0 -> 0           0 -> 0
=========================  ======  ===============  ===============

The goal (>= 80 % of NMPC's successes) was met on every cell but the cart-pole stabilize
case, whose failures were the default horizon's: 26 steps (0.52 s, from the pendulum's time
constant; with ``studies/benchmarks.toml``'s 50 both new defaults succeeded in 3/3 on seeds
20000-20002, the old MPPI 0/3). Since then ``linearization.plant_horizon`` gives an
integrating plant the longest horizon, 40 steps (chosen on seeds 10000-10004: NMPC+EKF 4/5 ->
5/5, MPPI 1/5 -> 5/5, PF-MPC 0/5 -> 5/5), and the cart-pole row, re-run on seeds 20000-20004
(``--first-seed 20000 --shipped-seeds 5 --plants cart_pole:stabilize --workers 1 --out
benchmarks/results/defaults_sampling_adaptive_integrating.json``), is NMPC+EKF 5/5, MPPI 5/5
(``mppi/old`` at the same horizon 3/5), PF-MPC 5/5 (old 0/5). ``nmpcbench run`` warns for a
cell whose defaults fail half their runs (``nmpcbench/study/default_check.py``). The paper's
plants keep the plain algorithms (``feedback = "auto"``), so their rows do not move. The JSON
goes to the committed ``benchmarks/results/`` only with ``--record``.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_text

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent / "tests"))

#: the old defaults spelled out (so ``old`` stays old), the new ones, and single ingredients
CELLS: dict[str, tuple[str, dict]] = {
    "nmpc": ("nmpc", {}),
    "mppi/old": ("mppi", {"feedback": "none", "law_sample": False, "adapt": 0.0}),
    "mppi/new": ("mppi", {}),
    "mppi/law": ("mppi", {"feedback": "none", "law_sample": True, "adapt": 0.0}),
    "mppi/lqr": ("mppi", {"feedback": "lqr", "law_sample": False, "adapt": 0.0}),
    "mppi/lqr+law": ("mppi", {"feedback": "lqr", "law_sample": True, "adapt": 0.0}),
    "mppi/lqr+law+adapt": ("mppi", {"feedback": "lqr", "law_sample": True, "adapt": 0.3}),
    "mppi/law+adapt": ("mppi", {"feedback": "none", "law_sample": True, "adapt": 0.3}),
    "pfmpc/old": ("pfmpc", {"feedback": "none", "law_particle": False, "x0": "particles"}),
    "pfmpc/new": ("pfmpc", {}),
    "pfmpc/law": ("pfmpc", {"feedback": "none", "law_particle": True}),
    "pfmpc/lqr": ("pfmpc", {"feedback": "lqr", "law_particle": False}),
    "pfmpc/lqr+law": ("pfmpc", {"feedback": "lqr", "law_particle": True, "x0": "particles"}),
    "pfmpc/lqr+law+mean": ("pfmpc", {"feedback": "lqr", "law_particle": True, "x0": "mean"}),
    "pfmpc/auto+law+mean": ("pfmpc", {"feedback": "auto", "law_particle": True,
                                      "x0": "mean"}),
}
SHIPPED = ["cart_pole:stabilize", "cart_pole:swingup", "van_de_vusse:setpoint",
           "quadruple_tank:minphase", "quadruple_tank:nonminphase", "bioreactor:setpoint",
           "bioreactor:unstable", "cstr:6.5min", "cart_spring:16s"]
TESTONLY_NAMES = ["oscillator", "inverted_pendulum", "hot_process"]


def make_plant(label: str):
    if ":" not in label:
        from plants_testonly import TESTONLY  # (test-only plants, never shipped)

        return TESTONLY[label]()
    from nmpcbench.plugins.registry import create_plant

    return create_plant(*label.split(":"))


def run_cell(job: tuple[str, str, list[int]]) -> dict:
    """One (plant, cell) over its seeds: per-seed outcomes, bias and jitter."""
    from nmpcbench.core.outcome import classify
    from nmpcbench.core.simulate import ClosedLoop
    from nmpcbench.plugins.registry import create_controller

    label, cell, seeds = job
    name, params = CELLS[cell]
    plant = make_plant(label)
    i = int(plant.reference.indices[0])
    band = float(plant.success_band[0])
    t0 = time.perf_counter()
    per_seed, bias, jitter, message, describe = {}, [], [], "", {}
    try:
        loop = ClosedLoop(plant, create_controller(name, params))
        d = loop.controller.describe()
        describe = {k: str(d[k]) for k in ("feedback_used", "estimator", "horizon_used")
                    if k in d}
    except Exception as exc:  # a controller that cannot be built on this plant
        return {"plant": label, "cell": cell, "per_seed": dict.fromkeys(seeds, "error"),
                "message": f"{type(exc).__name__}: {exc}", "describe": {}, "bias": None,
                "jitter": None, "seconds": time.perf_counter() - t0}
    for seed in seeds:
        try:
            run = loop.run(seed)
            per_seed[seed] = classify(run, plant)
        except Exception as exc:
            per_seed[seed], message = "error", f"{type(exc).__name__}: {exc}"
            continue
        if run.status == "ok":
            n = run.n_steps
            e = (run.r[int(0.75 * n):n, 0] - run.x[int(0.75 * n):n, i]) / band
            bias.append(abs(float(np.mean(e))))
            jitter.append(float(np.std(e)))
    return {"plant": label, "cell": cell, "per_seed": per_seed, "message": message,
            "describe": describe, "bias": float(np.median(bias)) if bias else None,
            "jitter": float(np.median(jitter)) if jitter else None,
            "seconds": time.perf_counter() - t0}


def fmt(v: float | None) -> str:
    return "  -  " if v is None else f"{v:5.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--first-seed", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=10, help="runs per test-only plant")
    ap.add_argument("--shipped-seeds", type=int, default=3, help="runs per shipped case")
    ap.add_argument("--cells", default="mppi/old,mppi/new,pfmpc/old,pfmpc/new")
    ap.add_argument("--plants", default="", help="comma-separated labels (default: all)")
    ap.add_argument("--workers", type=int, default=2)
    add_output_args(ap, "defaults_sampling_adaptive.json")
    a = ap.parse_args()
    cells = ["nmpc"] + [c for c in a.cells.split(",") if c and c != "nmpc"]
    unknown = [c for c in cells if c not in CELLS]
    if unknown:
        ap.error(f"unknown cells {unknown}; choose from {sorted(CELLS)}")
    labels = [p for p in a.plants.split(",") if p] or TESTONLY_NAMES + SHIPPED
    jobs = []
    for label in labels:
        n = a.seeds if ":" not in label else a.shipped_seeds
        seeds = list(range(a.first_seed, a.first_seed + n))
        jobs += [(label, cell, seeds) for cell in cells]
    with ProcessPoolExecutor(a.workers) as pool:
        rows = list(pool.map(run_cell, jobs))
    nmpc_ok = {r["plant"]: {s for s, k in r["per_seed"].items() if k == "success"}
               for r in rows if r["cell"] == "nmpc"}
    for r in rows:
        ok = {s for s, k in r["per_seed"].items() if k == "success"}
        ref = nmpc_ok[r["plant"]]
        r.update(successes=len(ok), runs=len(r["per_seed"]), nmpc_successes=len(ref),
                 successes_where_nmpc=len(ok & ref),
                 outcomes=dict(Counter(r["per_seed"].values())))
        print(f"{r['plant']:28s} {r['cell']:20s} {len(ok):2d}/{r['runs']}  vs NMPC "
              f"{len(ok & ref)}/{len(ref)}  bias {fmt(r['bias'])} jitter {fmt(r['jitter'])} "
              f"{json.dumps(r['outcomes']):40s} {r['seconds']:6.1f} s "
              f"{r['describe'].get('feedback_used', '')[:40]} {r['message'][:60]}", flush=True)
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=HERE).stdout.strip()
    out = {"first_seed": a.first_seed, "seeds": a.seeds, "shipped_seeds": a.shipped_seeds,
           "cells": {c: CELLS[c] for c in cells}, "commit": commit,
           "machine": platform.platform(),
           "note": "measured on a shared, loaded 2-core machine", "rows": rows}
    path = output_path(a)
    write_text(path, json.dumps(out, indent=1, default=str))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
