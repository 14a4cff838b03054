"""CACC beyond the CSTR: cart and spring 16 s and quadrotor case 1, what fails and what fixes it.

Usage: ``python benchmarks/cacc_beyond_cstr.py [--seeds 50] [--study-seeds 100]
[--sections before_after,budget,control_horizon,estimate,mppi] [--out PATH | --record]
[--plot-only]``

Sections (tuning and diagnosis on seeds 20000.. that no shipped study runs; the before/after
comparison on the study seeds 0..99):

- ``before_after``: success (the plant's band over the last quarter of every plateau), outcome
  counts and median ISE (``sum`` convention) of the ``robust`` and ``robust_blocked`` variants
  at Table 2's colony, and on the cart the robust colony's controls fed by a particle filter
  (``estimator = "pf"``), on seeds 0..S-1.
- ``budget``: success against the colony, Table 2's N x l_max scaled by 1/16 .. 16 (N and l_max
  each by the square root), for both variants. One CACC step evaluates N ants in each of l_max
  iterations (with ``coupling = "sequential"`` and a state block, as on the cart, the state
  block takes l_max more iterations of cheap measurement-only evaluations).
- ``control_horizon``: quadrotor case 1, robust variant, Table 2's colony, T_c = 1..T_p: success,
  median ISE, mean |u(k) - u(k-1)| per step and input (N m), and the spread of the final colony
  (the last pheromone sample) on the first and the last searched input, median over the steps
  of the last half of each run.
- ``estimate``: cart 16 s, robust variant: the colony's control search fed by the colony's own
  estimate (the variant), by an EKF, a particle filter, the true state; the colony's estimate
  with the innovation weight w_EE from 1 (Table 2) to 100 (w_prior = 1); RMSE of the position
  estimate (m, median over seeds).
- ``mppi``: MPPI (one iteration of K samples, its defaults otherwise) against K = 50 .. 3200 on
  both cases; on the cart with its default EKF and with the particle filter.

Writes every number to ``results/benchmarks/cacc_beyond_cstr.json`` (``--out PATH``; the committed
``benchmarks/results/cacc_beyond_cstr.json`` only with ``--record``; sections run again replace
their entry) and the curves to ``cacc_beyond_cstr.png`` beside it (``--plot-only`` redraws them,
from the recorded numbers if there are none at the output path).
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import platform
import time
from pathlib import Path

import numpy as np
from _results import add_output_args, atomic_path, default_path, output_path, write_results

from nmpcbench.controllers.paper import paper_parameters
from nmpcbench.core.metrics import evaluate, rmse
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = {"cart": ("cart_spring", "16s"), "quadrotor": ("quadrotor", "case1")}
TABLE2 = {"cart": "cart_spring", "quadrotor": "quadrotor_case1"}
SCALES = (1 / 16, 1 / 4, 1.0, 4.0, 16.0)
TUNING_SEED = 20000


def cell(case: str, name: str, params: dict, seeds: range, hook=None) -> dict:
    """One controller configuration over ``seeds``: outcomes, success rate, median ISE,
    position RMSE (cart), and the per-run numbers of ``hook(run, controller) -> dict``."""
    plant = create_plant(*CASES[case])
    ctrl = create_controller(name, params)
    loop = ClosedLoop(plant, ctrl)
    outcomes, ise, pos_rmse, extra = collections.Counter(), [], [], collections.defaultdict(list)
    t0 = time.perf_counter()
    for seed in seeds:
        progress, finish = hook(ctrl) if hook else (None, None)
        run = loop.run(seed, progress=progress)
        outcomes[classify(run, plant)] += 1
        ise.append(evaluate(run, "sum")["ISE"])
        if run.status == "ok" and np.all(np.isfinite(run.x_hat)):
            pos_rmse.append(float(rmse(run.x[:run.n_steps, :1], run.x_hat[:, :1])[0]))
        for k, v in (finish(run) if finish else {}).items():
            extra[k].append(v)
    ise_arr = np.array(ise, float)
    out = {"controller": name, "params": params, "runs": len(seeds),
           "seeds": [seeds.start, seeds.stop - 1], "outcomes": dict(outcomes),
           "success_rate": outcomes["success"] / len(seeds),
           "ISE_median": float(np.nanmedian(ise_arr)) if np.isfinite(ise_arr).any() else None,
           "wall_s": round(time.perf_counter() - t0, 2)}
    if case == "cart" and pos_rmse:
        out["rmse_x1_median_m"] = float(np.median(pos_rmse))
    for k, v in extra.items():
        out[k] = float(np.median(v))
    return out


def show(label: str, r: dict) -> None:
    fails = {k: v for k, v in r["outcomes"].items() if k != "success"}
    more = "".join(f"  {k} {r[k]:.3g}" for k in ("rmse_x1_median_m", "du_mean", "width_first",
                                                   "width_last") if k in r)
    ise = "-" if r["ISE_median"] is None else f"{r['ISE_median']:.4g}"
    print(f"  {label:44s} success {r['success_rate']:6.1%}  {fails or ''}  ISE med {ise}"
          f"{more}  ({r['wall_s']:.0f} s)", flush=True)


def colony(case: str, scale: float) -> dict:
    """Table 2's N and l_max of the case scaled so that N x l_max scales by ``scale``."""
    t2 = paper_parameters(TABLE2[case])
    f = math.sqrt(scale)
    return {"N": max(4, round(t2["N"] * f)), "l_max": max(2, round(t2["l_max"] * f))}


def before_after(seeds: range) -> dict:
    out = {}
    for case in CASES:
        print(f"{CASES[case]} seeds {seeds.start}..{seeds.stop - 1}")
        rows = [("robust", {"variant": "robust"}),
                ("robust_blocked", {"variant": "robust_blocked"})]
        if case == "cart":
            rows.append(("robust, estimator pf", {"variant": "robust", "estimator": "pf"}))
        out[case] = {}
        for label, params in rows:
            out[case][label] = r = cell(case, "cacc", params, seeds)
            show(label, r)
    return out


def budget(seeds: range) -> dict:
    out = {}
    for case in CASES:
        print(f"{CASES[case]}: success against the colony (N x l_max / Table 2's)")
        out[case] = []
        for variant in ("robust", "robust_blocked"):
            for scale in SCALES:
                params = {"variant": variant, **colony(case, scale)}
                r = cell(case, "cacc", params, seeds)
                r.update(scale=scale, evaluations=params["N"] * params["l_max"])
                out[case].append(r)
                show(f"{variant} N {params['N']} l_max {params['l_max']} (x{scale:g})", r)
    return out


def colony_spread_hook(ctrl):
    """Per run: mean |du| per step and input, spread of the final colony on the first and last
    searched input (median over the steps of the second half)."""
    spreads = []

    def progress(k, K):
        if k > K // 2:
            U = ctrl.chi[:, ctrl.nx:].reshape(ctrl.chi.shape[0], ctrl.settings.T_c, -1)
            spreads.append(U.std(axis=0).mean(axis=1))

    def finish(run):
        half = run.u[len(run.u) // 2:]
        s = np.array(spreads)
        return {"du_mean": float(np.abs(np.diff(half, axis=0)).mean()),
                "width_first": float(np.median(s[:, 0])), "width_last": float(np.median(s[:, -1]))}

    return progress, finish


def control_horizon(seeds: range) -> dict:
    print(f"{CASES['quadrotor']}: robust variant, Table 2's colony, control horizon T_c")
    T_p = int(paper_parameters(TABLE2["quadrotor"])["T_p"])
    out = []
    for T_c in range(1, T_p + 1):
        r = cell("quadrotor", "cacc", {"variant": "robust", "T_c": T_c}, seeds,
                 hook=colony_spread_hook)
        r["T_c"] = T_c
        out.append(r)
        show(f"T_c {T_c}", r)
    return out


def estimate(seeds: range) -> dict:
    print(f"{CASES['cart']}: what the colony's controls do with other estimates")
    out = {"estimator": [], "w_EE": []}
    for est in ("colony", "ekf", "pf", "true"):
        r = cell("cart", "cacc", {"variant": "robust", "estimator": est}, seeds)
        out["estimator"].append(r)
        show(f"estimator {est}", r)
    for w in (1.0, 3.0, 10.0, 30.0, 100.0):
        r = cell("cart", "cacc", {"variant": "robust", "w_EE": w}, seeds)
        out["w_EE"].append(r)
        show(f"colony estimate, w_EE {w:g}", r)
    return out


def mppi(seeds: range) -> dict:
    out = {}
    for case in CASES:
        print(f"{CASES[case]}: MPPI against its sample count")
        out[case] = []
        for est in (("auto", "pf") if case == "cart" else ("auto",)):
            for K in (50, 200, 800, 3200):
                r = cell(case, "mppi", {"samples": K, "estimator": est}, seeds)
                out[case].append(r)
                show(f"MPPI K {K} estimator {est}", r)
    return out


def plot(res: dict, path: Path) -> None:
    """Success against evaluations per step (colony N x l_max, MPPI K) on both cases and
    against the control horizon on the quadrotor, from the results ``res``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for ax, case in zip(axes[:2], CASES, strict=True):
        for variant, style in (("robust", "o-"), ("robust_blocked", "s--")):
            rows = [r for r in res.get("budget", {}).get(case, [])
                    if r["params"]["variant"] == variant]
            if rows:
                ax.semilogx([r["evaluations"] for r in rows],
                            [100 * r["success_rate"] for r in rows], style,
                            label=f"CACC {variant}")
        for est, style in (("auto", "^-"), ("pf", "v-")):
            rows = [r for r in res.get("mppi", {}).get(case, [])
                    if r["params"]["estimator"] == est]
            if rows:
                what = "EKF" if case == "cart" else "true state"
                ax.semilogx([r["params"]["samples"] for r in rows],
                            [100 * r["success_rate"] for r in rows], style,
                            label=f"MPPI ({what if est == 'auto' else 'PF'})")
        if case == "cart":
            for r in res.get("estimate", {}).get("estimator", []):
                if r["params"]["estimator"] in ("pf", "true"):
                    ax.axhline(100 * r["success_rate"], ls=":", color="grey")
                    ax.text(ax.get_xlim()[0], 100 * r["success_rate"] + 1,
                            f" CACC robust, estimator {r['params']['estimator']}", fontsize=8)
        t2 = paper_parameters(TABLE2[case])
        ax.axvline(t2["N"] * t2["l_max"], ls="--", color="lightgrey")  # Table 2's colony
        ax.set(title=" ".join(CASES[case]), xlabel="rollouts per step (N x l_max, or K)",
               ylabel="success [%]", ylim=(-3, 105))
        ax.legend(fontsize=8)
    rows = res.get("control_horizon", [])
    if rows:
        axes[2].plot([r["T_c"] for r in rows], [100 * r["success_rate"] for r in rows], "o-")
        axes[2].set(title="quadrotor case1, robust, Table 2 colony", xlabel="T_c (T_p = 8)",
                    ylabel="success [%]", ylim=(-3, 105))
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    print(f"figure: {path}")


SECTIONS = {"before_after": before_after, "budget": budget, "control_horizon": control_horizon,
            "estimate": estimate, "mppi": mppi}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50, help="tuning/diagnosis seeds from 20000")
    ap.add_argument("--study-seeds", type=int, default=100, help="seeds 0.. for before_after")
    ap.add_argument("--sections", default=",".join(SECTIONS))
    add_output_args(ap, "cacc_beyond_cstr.json")
    ap.add_argument("--plot-only", action="store_true",
                    help="only draw the figure from the output's (else the recorded) numbers")
    args = ap.parse_args()
    path = output_path(args)
    res = json.loads(path.read_text()) if path.exists() else {}
    if args.plot_only:
        recorded = default_path(args.output_name, record=True)
        if not res and recorded.exists():
            res = json.loads(recorded.read_text())
        plot(res, path.with_suffix(".png"))
        return
    res.update(machine=platform.processor() or platform.machine(), python=platform.python_version(),
               convention="sum")
    tuning = range(TUNING_SEED, TUNING_SEED + args.seeds)
    for name in args.sections.split(","):
        seeds = range(args.study_seeds) if name == "before_after" else tuning
        res[name] = SECTIONS[name](seeds)
        write_results(path, res, indent=2)  # after every section: a partial run counts
    plot(res, path.with_suffix(".png"))


if __name__ == "__main__":
    main()
