"""Sampling-based MPC against gradient NMPC: step time at comparable sample budgets, and the
closed-loop ISE against compute time per step (the trade-off figure).

Usage: ``python benchmarks/bench_sampling.py [--out PATH.json | --record] [--quick]``

Budgets: CACC evaluates N ants in each of l_max iterations (N x l_max rollouts per step; Table 2
values per problem); MPPI samples K = N x l_max sequences once; PF-MPC carries the same number
of control particles (plus its state particle filter). NMPC (IPOPT, SQP with qrqp, RTI) is the
gradient reference. Each configuration runs over several seeds; step times are the median and
p95 of all steps but the first (k = 0 builds the Functions), criteria the mean over seeds (sum
convention). Writes ``bench_sampling.json`` and ``tradeoff.png``/``.pdf`` beside it: into
``results/benchmarks/`` by default, beside ``--out``, or into the committed ``benchmarks/results/``
with ``--record``.
Target (real time with margin): MPPI with K = 200, T_p = 10 on the CSTR <= 0.5 ms per step.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np
from _results import add_output_args, atomic_path, output_path, write_results

from nmpcbench.controllers.paper import paper_parameters
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins import registry

CASES = [("cstr", "6.5min"), ("cart_spring", "16s"), ("quadrotor", "case1")]


def measure(plant, name: str, params: dict, seeds: range) -> dict:
    """Median/p95 step time (ms), mean ISE and success count of one configuration."""
    times, ise, ok = [], [], 0
    for seed in seeds:
        run = simulate(plant, registry.create_controller(name, params), seed)
        times.append(run.step_time[1:])
        ise.append(evaluate(run)["ISE"])
        ok += classify(run, plant) == "success"
    ms = np.concatenate(times) * 1e3
    ms = ms[np.isfinite(ms)]
    return {"controller": name, "params": params, "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)), "ISE": float(np.nanmean(ise)),
            "success": int(ok), "runs": len(seeds)}


def budgets(plant) -> list[tuple[str, str, dict]]:
    """(label, controller, params) at the Table 2 sample budget of the plant's problem."""
    t2 = paper_parameters(plant.problem_id)
    budget = int(t2["N"] * t2["l_max"])
    rows = [("CACC paper", "cacc", {}), ("CACC robust", "cacc", {"variant": "robust"}),
            (f"MPPI K={budget}", "mppi", {"samples": budget}),
            (f"PF-MPC {budget}", "pfmpc", {"particles": budget}),
            ("NMPC ipopt", "nmpc", {"solver": "ipopt"}), ("NMPC sqp", "nmpc", {"solver": "sqp"})]
    return [r for r in rows if r[1] in registry.names("controller")]


def tradeoff(plant, seeds: range, quick: bool) -> list[dict]:
    """ISE against step time on one plant, sweeping each method's budget."""
    sweeps = {
        "cacc": [{"variant": "robust", "N": n} for n in ((10, 20) if quick else (10, 20, 40, 80))],
        "mppi": [{"samples": k} for k in ((50, 200) if quick else (50, 100, 200, 400, 800))],
        "pfmpc": [{"particles": k} for k in ((50, 200) if quick else (50, 100, 200, 400, 800))],
        "nmpc": [{"solver": s} for s in ("ipopt", "sqp", "rti")],
    }
    out = []
    for name, grid in sweeps.items():
        if name not in registry.names("controller"):
            continue
        for params in grid:
            out.append(measure(plant, name, params, seeds))
            r = out[-1]
            print(f"  {name:6s} {json.dumps(params):32s} {r['median_ms']:8.3f} ms  "
                  f"ISE {r['ISE']:.4g}  success {r['success']}/{r['runs']}")
    return out


def plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for i, name in enumerate(dict.fromkeys(r["controller"] for r in rows)):
        pts = sorted((r["median_ms"], r["ISE"]) for r in rows if r["controller"] == name)
        ax.plot(*zip(*pts, strict=True), "o-", color=f"C{i}", label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("median compute time per step [ms]")
    ax.set_ylabel("ISE (sum convention)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    for suffix in (".png", ".pdf"):
        with atomic_path(path.with_suffix(suffix)) as tmp:
            fig.savefig(tmp, dpi=130)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_output_args(ap, "bench_sampling.json")
    ap.add_argument("--quick", action="store_true", help="fewer seeds and configurations")
    args = ap.parse_args()
    seeds = range(2 if args.quick else 5)
    res: dict = {"machine": platform.processor() or platform.machine(),
                 "python": platform.python_version(), "budgets": {}}
    for name, case in CASES:
        plant = registry.create_plant(name, case)
        print(f"{plant.problem_id} ({case}): step time at the Table 2 budget")
        rows = []
        for label, ctrl, params in budgets(plant):
            r = measure(plant, ctrl, params, seeds) | {"label": label}
            rows.append(r)
            print(f"  {label:16s} median {r['median_ms']:7.3f} ms  p95 {r['p95_ms']:7.3f} ms  "
                  f"ISE {r['ISE']:10.4g}  success {r['success']}/{r['runs']}")
        res["budgets"][plant.problem_id] = rows
    plant = registry.create_plant("cstr", "15min")
    print("CSTR 15 min: ISE against compute time")
    res["tradeoff_cstr_15min"] = tradeoff(plant, seeds, args.quick)
    plot(res["tradeoff_cstr_15min"], output_path(args, "tradeoff.png"),
         "CSTR 15 min: closed-loop ISE vs compute time per step")
    write_results(output_path(args), res, indent=2)
    print(f"and {output_path(args, 'tradeoff.png')} (.pdf)")


if __name__ == "__main__":
    main()
