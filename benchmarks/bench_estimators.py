"""Estimators side by side: EKF, UKF, particle filter and MHE on the same data, one process.

    python benchmarks/bench_estimators.py [--seeds 20] [--only shadow|cacc|loop]
                                          [--out PATH | --record]

1. ``shadow``: update time and accuracy. Per plant case and seed, the data (y(k), u(k-1)) come
   from one closed-loop run of NMPC on the true state (``estimator = "true"``): a realistic
   input sequence that none of the compared estimators influences. Every estimator filters
   the same data; at each step they are called one after the other (interleaved, so load on
   the machine hits them alike). Reported per estimator: median and 95th percentile of the
   wall time and of the thread's CPU time of ``update`` in ms (steps k >= 1; k = 0 has no
   prediction; the CPU time leaves out time the process waited for a core), RMSE of every state
   over all steps (the study tables' convention, :func:`nmpcbench.core.metrics.rmse`; the
   initial error weighs heavily) and over the last three quarters of the run ("settled"),
   mean and std over seeds, the fraction of samples within 3 predicted std (from step 1),
   the MHE's solver fallbacks, and the median ``reset`` time. Besides the default MHE, variants
   show what each design choice costs or buys (window, arrival cost, Hessian, hard box,
   IPOPT; on uniform noise a measurement-noise bound at the noise's support).
2. ``cacc``: CACC's joint estimate against the filters. CACC (``variant = "paper"`` and
   ``"robust"``) runs in closed loop per seed; its own estimate of the unmeasured state is
   compared with EKF, UKF, PF and MHE filtering the same run's measurements and applied inputs
   (a diverged run counts up to the step it left the box). Reported: RMSE of the unmeasured
   state over all steps and settled, mean / median over seeds, and the paired difference
   MHE - CACC.
3. ``loop``: NMPC with each estimator in the loop (the estimate now steers the plant):
   RMSE of the unmeasured state, success rate, NMPC step time.

Timings on a shared machine are noisy: read the medians, and the ratios between estimators
measured in the same loop. The JSON records the load average at the start and the end.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.metrics import rmse
from nmpcbench.core.model import measured_states
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, controller_rng, make_problem
from nmpcbench.plugins.registry import create_controller, create_estimator, create_plant

#: (label, estimator, params); the MHE variants show what each design choice costs or buys
ESTIMATORS = [
    ("ekf", "ekf", {}), ("ukf", "ukf", {}), ("pf", "pf", {"n_particles": 500}),
    ("mhe", "mhe", {}),
    ("mhe N=5", "mhe", {"window": 5}), ("mhe N=20", "mhe", {"window": 20}),
    ("mhe smoothed", "mhe", {"arrival": "smoothed"}),
    ("mhe gauss-newton", "mhe", {"hessian": "gauss-newton"}),
    ("mhe hard box", "mhe", {"state_bounds": "hard"}),
    ("mhe ipopt", "mhe", {"solver": "ipopt"}),
]
#: on uniform noise only: the bound at the noise's exact support (on Gaussian data it misstates
#: the noise, windows become infeasible and qpOASES fills the log with their errors)
UNIFORM_ONLY = [("mhe v_bound=sqrt3", "mhe", {"v_bound": 3**0.5})]
SHADOW_CASES = [("cstr", "6.5min", "gaussian"), ("cstr", "6.5min", "uniform"),
                ("cart_spring", "16s", "gaussian"), ("quadrotor", "case2", "gaussian")]
CACC_CASES = [("cstr", "6.5min"), ("cart_spring", "16s")]
FILTERS = [("ekf", "ekf", {}), ("ukf", "ukf", {}), ("pf", "pf", {"n_particles": 500}),
           ("mhe", "mhe", {})]


def _unmeasured(plant) -> list[int]:
    seen = measured_states(plant)
    return [i for i in range(plant.n) if i not in seen]


def _stats(a) -> dict:
    a = np.asarray(a, float)
    return {"mean": a.mean(axis=0).tolist(), "std": a.std(axis=0).tolist(),
            "median": np.median(a, axis=0).tolist(), "max": a.max(axis=0).tolist()}


class Shadow:
    """Estimators filtering one run's data side by side, each update timed."""

    def __init__(self, problem, specs) -> None:
        self.labels = [label for label, _, _ in specs]
        self.est = []
        for _, name, params in specs:
            e = create_estimator(name, params)
            e.build(problem)
            self.est.append(e)
        self.n = problem.model.n

    def run(self, y, u, u0, seed) -> dict:
        """Filter y (K, m) with inputs u (K, s); returns per label X_hat, diag P, times, and
        reset times."""
        K = len(y)
        out = {lab: {"x_hat": np.full((K, self.n), np.nan), "var": np.full((K, self.n), np.nan),
                     "t": np.empty(K), "cpu": np.empty(K), "t_reset": 0.0}
               for lab in self.labels}
        perf, cpu = time.perf_counter, time.thread_time
        for lab, e in zip(self.labels, self.est, strict=True):
            t0 = perf()
            e.reset(controller_rng(seed))
            out[lab]["t_reset"] = perf() - t0
        for k in range(K):
            u_prev = u[k - 1] if k else u0
            for lab, e in zip(self.labels, self.est, strict=True):
                c0, t0 = cpu(), perf()
                xh = e.update(k, y[k], u_prev)
                out[lab]["t"][k] = perf() - t0
                out[lab]["cpu"][k] = cpu() - c0
                out[lab]["x_hat"][k] = xh
                out[lab]["var"][k] = np.diag(e.P)
        for lab, e in zip(self.labels, self.est, strict=True):
            out[lab]["fallbacks"] = int(getattr(e, "n_fallbacks", 0))
        return out


def _valid_steps(run) -> int:
    """Steps with a measurement (a diverged run stops early)."""
    ok = np.all(np.isfinite(run.y), axis=1)
    return int(np.argmin(ok)) if not ok.all() else len(ok)


def bench_shadow(seeds: int) -> list[dict]:
    rows = []
    for name, case, noise in SHADOW_CASES:
        plant = create_plant(name, case, noise)
        problem = make_problem(plant)
        loop = ClosedLoop(plant, create_controller("nmpc", {"solver": "sqp",
                                                             "estimator": "true"}))
        specs = ESTIMATORS + (UNIFORM_ONLY if noise == "uniform" else [])
        shadow = Shadow(problem, specs)
        acc = {lab: {"rmse": [], "settled": [], "within": [], "t": [], "cpu": [],
                     "t_reset": [], "fallbacks": 0} for lab in shadow.labels}
        for seed in range(seeds):
            run = loop.run(seed)
            K = _valid_steps(run)
            out = shadow.run(run.y[:K], run.u[:K], plant.u0, seed)
            for lab, o in out.items():
                a = acc[lab]
                a["rmse"].append(rmse(run.x[:K], o["x_hat"]))
                a["settled"].append(rmse(run.x[K // 4:K], o["x_hat"][K // 4:]))
                z = np.abs(run.x[1:K] - o["x_hat"][1:]) / np.sqrt(np.maximum(o["var"][1:],
                                                                               1e-300))
                a["within"].append(np.mean(z <= 3, axis=0))
                a["t"] += list(o["t"][1:])
                a["cpu"] += list(o["cpu"][1:])
                a["t_reset"].append(o["t_reset"])
                a["fallbacks"] += o["fallbacks"]
        print(f"\n  {name} {case} ({noise} noise), {seeds} seeds, data from NMPC on the true "
              f"state; RMSE per state ({', '.join(s.name + ' ' + s.unit for s in plant.states)})")
        for lab in shadow.labels:
            a = acc[lab]
            t, tc = np.asarray(a["t"]) * 1e3, np.asarray(a["cpu"]) * 1e3
            row = {"plant": name, "case": case, "noise": noise, "estimator": lab,
                   "params": next(p for lb, _, p in specs if lb == lab),
                   "update_median_ms": float(np.median(t)),
                   "update_p95_ms": float(np.percentile(t, 95)),
                   "update_cpu_median_ms": float(np.median(tc)),
                   "update_cpu_p95_ms": float(np.percentile(tc, 95)),
                   "reset_median_ms": float(np.median(a["t_reset"]) * 1e3),
                   "rmse": _stats(a["rmse"]), "rmse_settled": _stats(a["settled"]),
                   "within_3std": _stats(a["within"])["mean"],
                   "fallbacks": a["fallbacks"], "updates": int(t.size + seeds)}
            rows.append(row)
            print(f"    {lab:17s} update {row['update_median_ms']:6.3f} ms (p95 "
                  f"{row['update_p95_ms']:6.3f}; cpu {row['update_cpu_median_ms']:6.3f}, p95 "
                  f"{row['update_cpu_p95_ms']:6.3f})  reset {row['reset_median_ms']:6.4f} ms  RMSE "
                  + " ".join(f"{m:9.3g} ±{s:8.2g}" for m, s in zip(
                      row["rmse"]["mean"], row["rmse"]["std"], strict=True))
                  + "  settled " + " ".join(f"{m:9.3g}" for m in row["rmse_settled"]["mean"])
                  + "  3std " + " ".join(f"{w:4.2f}" for w in row["within_3std"])
                  + f"  fallbacks {a['fallbacks']}", flush=True)
    return rows


def bench_cacc(seeds: int) -> list[dict]:
    rows = []
    for name, case in CACC_CASES:
        plant = create_plant(name, case)
        problem = make_problem(plant)
        hidden = _unmeasured(plant)
        shadow = Shadow(problem, FILTERS)
        for variant in ("paper", "robust"):
            loop = ClosedLoop(plant, create_controller("cacc", {"variant": variant}))
            labels = ["cacc", *shadow.labels]
            per, settled = {lab: [] for lab in labels}, {lab: [] for lab in labels}
            status = []
            for seed in range(seeds):
                run = loop.run(seed)
                K = _valid_steps(run)
                status.append(classify(run, plant))
                out = shadow.run(run.y[:K], run.u[:K], plant.u0, seed)
                x_hat = {"cacc": run.x_hat[:K], **{lab: o["x_hat"] for lab, o in out.items()}}
                for lab, xh in x_hat.items():
                    per[lab].append(rmse(run.x[:K], xh)[hidden])
                    settled[lab].append(rmse(run.x[K // 4:K], xh[K // 4:])[hidden])
            diff = np.asarray(per["mhe"]) - np.asarray(per["cacc"])
            row = {"plant": name, "case": case, "cacc_variant": variant,
                   "unmeasured": [plant.states[i].name for i in hidden],
                   "outcomes": {s: status.count(s) for s in sorted(set(status))},
                   "rmse": {lab: _stats(v) for lab, v in per.items()},
                   "rmse_settled": {lab: _stats(v) for lab, v in settled.items()},
                   "rmse_per_seed": {lab: np.asarray(v).tolist() for lab, v in per.items()},
                   "mhe_minus_cacc": _stats(diff),
                   "mhe_better_seeds": int(np.sum(diff < 0, axis=0)[0])}
            rows.append(row)
            unit = plant.states[hidden[0]].unit
            print(f"\n  {name} {case}, CACC {variant} ({row['outcomes']}), RMSE of "
                  f"{row['unmeasured'][0]} in {unit} over {seeds} seeds, mean / median, all "
                  "steps and settled:")
            for lab in labels:
                v, w = np.asarray(per[lab])[:, 0], np.asarray(settled[lab])[:, 0]
                print(f"    {lab:6s} {v.mean():10.4g} / {np.median(v):10.4g}    "
                      f"{w.mean():10.4g} / {np.median(w):10.4g}", flush=True)
            print(f"    MHE - CACC: mean {diff.mean():.4g}, MHE better in "
                  f"{row['mhe_better_seeds']} of {seeds} seeds")
    return rows


def bench_loop(seeds: int) -> list[dict]:
    rows = []
    for name, case in CACC_CASES:
        plant = create_plant(name, case)
        hidden = _unmeasured(plant)
        print(f"\n  {name} {case}: NMPC (sqp) with each estimator in the loop, {seeds} seeds")
        for label, est, params in FILTERS:
            loop = ClosedLoop(plant, create_controller(
                "nmpc", {"solver": "sqp", "estimator": est, "estimator_params": params}))
            err, succ, t = [], 0, []
            for seed in range(seeds):
                run = loop.run(seed)
                K = _valid_steps(run)
                err.append(rmse(run.x[:K], run.x_hat[:K])[hidden][0])
                succ += classify(run, plant) == "success"
                t += list(run.step_time[1:K])
            row = {"plant": name, "case": case, "estimator": label,
                   "rmse_unmeasured": _stats(err), "success_rate": succ / seeds,
                   "step_median_ms": float(np.median(t) * 1e3)}
            rows.append(row)
            print(f"    nmpc+{label:4s} RMSE {np.mean(err):9.4g} ± {np.std(err):8.2g}  "
                  f"success {succ / seeds:4.2f}  step {row['step_median_ms']:6.3f} ms",
                  flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--only", choices=["shadow", "cacc", "loop"])
    add_output_args(ap, "bench_estimators.json")
    args = ap.parse_args(argv)
    result = {"machine": platform.platform(), "python": sys.version.split()[0],
              "seeds": args.seeds, "load_start": list(os.getloadavg())}
    if args.only in (None, "shadow"):
        print("Update time and accuracy on the same data (interleaved):")
        result["shadow"] = bench_shadow(args.seeds)
    if args.only in (None, "cacc"):
        print("\nCACC's joint estimate against the filters on CACC's own runs:")
        result["cacc"] = bench_cacc(args.seeds)
    if args.only in (None, "loop"):
        print("\nNMPC with each estimator in the loop:")
        result["loop"] = bench_loop(args.seeds)
    result["load_end"] = list(os.getloadavg())
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
