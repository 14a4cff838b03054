"""NMPC on every shipped case: SQP iterations, failures, IPOPT retries and step times per step.

    python benchmarks/bench_nmpc_cases.py [--seeds 3] [--first-seed 10000]
        [--configs default,gn] [--cases cstr-6.5,...] [--record | --out PATH]

Cases: the paper's five NMPC cases (CSTR 6.5 and 15 min, cart and spring 16 s, quadrotor case 1
with the true state and case 2, as ``studies/paper_table5.toml``) and the seven cases of
``studies/benchmarks.toml`` with that study's horizons (cart-pole stabilize 50 and swing-up 75
steps, quadruple tank non-minimum phase 80; elsewhere the controller's default; configuration
``study`` adds the solver that study sets, :data:`STUDY_PARAMS`). NMPC with the
EKF (quadrotor case 1: the true state), on held-out seeds 10000.. (the studies evaluate seeds
0..~6000, so nothing here is chosen on them).

Configurations (``--configs``, :data:`CONFIGS`): NMPC parameters on top of the case's; they run
interleaved (for each seed, every configuration in turn) in one process, so their times are
taken under the same load: compare times as ratios within one run of this script.

Per case and configuration (over all steps of all seeds, the first step of each run left out
of the times: it includes CasADi's first-call setup):
- ``iter``: SQP iterations per step (the screening solve's plus the full problem's, where both
  ran), median, p95 and max; ``iter_fail``: steps where the primary solver failed;
- ``continued``: solves the exact-Hessian continuation took over (``continued_ok``: and
  finished);
- ``retry``: steps where a retry ran (``ipopt_runs``: IPOPT among them; ``exact_fallback``:
  steps whose input the exact-Hessian SQP retry made), ``unrecovered``: steps whose input
  came from no converged solve (plan fallback or hold);
- statuses of the primary solver, counted;
- step time (``controller.step``, estimator included): median, p95, max (ms) and p95/median;
- ``solver_share``: time inside the NLP solvers (primary, screening and retry ``nlpsol``
  calls) over the step time, summed over steps;
- ``cpu``: the step's CPU time of this thread (``time.thread_time``): median, p95 and
  p95/median, which a loaded machine's preemption does not inflate as it does wall times;
- ISE (``sum`` convention) mean over seeds and, for every configuration after the first, its
  paired mean difference to the first relative to the first's mean (same OCP within
  tolerance: ~0).

The JSON result goes to the committed ``benchmarks/results/bench_nmpc_cases.json`` only with
``--record`` (else ``--out PATH`` or ``results/benchmarks/``).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections import Counter
from pathlib import Path

import casadi as ca
import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.controllers.nmpc import chain
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

HERE = Path(__file__).parent
CASES = {  # label: (plant, case, estimator, NMPC parameters of the study)
    "cstr-6.5": ("cstr", "6.5min", "ekf", {}),
    "cstr-15": ("cstr", "15min", "ekf", {}),
    "cart-16": ("cart_spring", "16s", "ekf", {}),
    "quad-1": ("quadrotor", "case1", "true", {}),
    "quad-2": ("quadrotor", "case2", "ekf", {}),
    "cartpole-stab": ("cart_pole", "stabilize", "ekf", {"horizon": 50}),
    "cartpole-swing": ("cart_pole", "swingup", "ekf", {"horizon": 75}),
    "vdv": ("van_de_vusse", "setpoint", "ekf", {}),
    "qt-min": ("quadruple_tank", "minphase", "ekf", {}),
    "qt-nonmin": ("quadruple_tank", "nonminphase", "ekf", {"horizon": 80}),
    "bio-set": ("bioreactor", "setpoint", "ekf", {}),
    "bio-unst": ("bioreactor", "unstable", "ekf", {}),
}
#: the solver ``studies/benchmarks.toml`` sets per case (config ``"study"``)
STUDY_PARAMS = {"cartpole-swing": {"solver": "fatrop"}, "qt-nonmin": {"solver": "fatrop"},
                "bio-unst": {"solver": "fatrop"}}
CONFIGS = {  # label: NMPC parameters (stats always: iterations of every solve)
    "default": {},  # the controller's defaults, whatever they are
    "ad-casadi": {"jacobian": "casadi"},  # CasADi's AD mode for the SQP's Jacobian (before)
    "study": {},  # the defaults and the study's solver (STUDY_PARAMS)
    "exact-retry": {"retry": "exact-ipopt"},  # GN SQP, then exact-Hessian SQP, then IPOPT
    "exact-retry-15": {"retry": "exact-ipopt", "max_iter": 15},
    "exact-retry-10": {"retry": "exact-ipopt", "max_iter": 10},
    "screen-hpipm": {"screen_qp_solver": "hpipm"},  # screening on HPIPM, as the full problem
    "screen-qrqp": {"screen_qp_solver": "qrqp"},  # screening on qrqp, the full problem on HPIPM
    # the defaults before the screening solve moved to qrqp, spelled out
    "before": {"solver": "sqp", "qp_solver": "hpipm", "screen_qp_solver": "hpipm",
               "hessian": "gauss-newton", "dual_tol": "scaled", "eval_path": "interpreted"},
    # the defaults before warm_multipliers = "complementary" and continuation = "exact": the
    # accepted solution's multipliers into the next warm start as returned, the Gauss-Newton
    # SQP to max_iter (30), then IPOPT
    "old-defaults": {"warm_multipliers": "as_returned", "continuation": "none"},
    "as-returned": {"warm_multipliers": "as_returned"},  # the multipliers as returned only
    "no-continuation": {"continuation": "none"},  # no exact-Hessian continuation only
    # the exact-Hessian SQP continues an unconverged Gauss-Newton SQP from its iterate, after
    # 30 or 15 Gauss-Newton iterations (the default: 10)
    "cont-30": {"continuation_after": 30},
    "cont-15": {"continuation_after": 15},
    "compiled": {"eval_path": "compiled"},  # the defaults on compiled NLP functions
    "qrqp-compiled": {"qp_solver": "qrqp", "eval_path": "compiled"},
    "exact": {"solver": "sqp", "qp_solver": "hpipm", "hessian": "exact",
              "dual_tol": "absolute"},
    "exact-ls0": {"solver": "sqp", "qp_solver": "hpipm", "hessian": "exact",
                  "dual_tol": "absolute", "solver_options": {"max_iter_ls": 0}},
    "gn": {"solver": "sqp", "qp_solver": "hpipm", "hessian": "gauss-newton",
           "dual_tol": "absolute"},
    "gn-ls0": {"solver": "sqp", "qp_solver": "hpipm", "hessian": "gauss-newton",
               "dual_tol": "absolute", "solver_options": {"max_iter_ls": 0}},
    "gn-rel": {"solver": "sqp", "qp_solver": "hpipm", "hessian": "gauss-newton",
               "dual_tol": "scaled"},
    "exact-rel": {"solver": "sqp", "qp_solver": "hpipm", "hessian": "exact",
                  "dual_tol": "scaled"},
    "ipopt": {"solver": "ipopt"},
    "fatrop": {"solver": "fatrop"},
    "qrqp": {"solver": "sqp", "qp_solver": "qrqp"},
    "hpipm-speed": {"solver": "sqp", "qp_solver": "hpipm",
                    "solver_options": {"qpsol_options": {"hpipm": {"mode": "speed"}}}},
}


class _Timer:
    """Wraps ``chain.Bound.run``: time inside the solvers and the SQP iterations per step."""

    def __init__(self) -> None:
        self.solver_s = 0.0
        self.iters = 0
        self.ipopt_runs = 0
        self._orig = chain.Bound.run
        timer = self

        def run(bound):
            t0 = time.perf_counter()
            out = timer._orig(bound)
            timer.solver_s += time.perf_counter() - t0
            if bound.solver.name != "ipopt" or not timer._primary_is_sqp:
                timer.iters += max(out[2], 0)
            else:  # the IPOPT retry of another primary solver
                timer.ipopt_runs += 1
            return out

        self._run = run
        self._primary_is_sqp = True

    def __enter__(self) -> _Timer:
        chain.Bound.run = self._run
        return self

    def __exit__(self, *exc: object) -> None:
        chain.Bound.run = self._orig

    def take(self) -> tuple[float, int]:
        out = (self.solver_s, self.iters)
        self.solver_s, self.iters = 0.0, 0
        return out


def ctrl_solver(loop: ClosedLoop) -> str:
    """The NMPC's primary solver (``sqp``, ``rti``, ``ipopt`` or ``fatrop``)."""
    return loop.controller.config.solver


def run_case(case: str, configs: list[str], seeds: list[int]) -> dict[str, dict]:
    """Every configuration on every seed of ``case``, interleaved by seed."""
    name, plant_case, est, params = CASES[case]
    plant = create_plant(name, plant_case)
    loops = {}
    for c in configs:
        study = STUDY_PARAMS.get(case, {}) if c == "study" else {}
        ctrl = create_controller("nmpc", {**params, **CONFIGS[c], **study, "estimator": est,
                                          "stats": "always"})
        loops[c] = ClosedLoop(plant, ctrl)
    per = {c: {"iter": [], "fail": 0, "retry": 0, "ipopt": 0, "exact": 0, "unrec": 0,
               "status": Counter(), "continued": 0, "continued_ok": 0,
               "step": [], "solver": [], "cpu": [], "ise": []} for c in configs}
    timer = _Timer()
    for seed in seeds:
        for c in configs:
            loop, acc = loops[c], per[c]
            timer._primary_is_sqp = ctrl_solver(loop) != "ipopt"
            ctrl = loop.controller
            orig_step = ctrl.step
            solver_t: list[float] = []
            iters: list[int] = []
            cpu: list[float] = []

            def step(k, y, _orig=orig_step, _st=solver_t, _it=iters, _cpu=cpu):
                timer.take()
                c0 = time.thread_time()
                out = _orig(k, y)
                _cpu.append(time.thread_time() - c0)
                s, i = timer.take()
                _st.append(s)
                _it.append(i)
                return out

            ctrl.step = step
            ipopt_before = timer.ipopt_runs
            with timer:
                run = loop.run(seed)
            acc["ipopt"] += timer.ipopt_runs - ipopt_before
            del ctrl.step
            infos = run.info
            acc["iter"] += iters[1:]
            acc["fail"] += sum(bool(i["fallback"]) for i in infos)
            acc["retry"] += sum("retry_status" in i for i in infos)
            acc["exact"] += sum(i["source"] == "exact_fallback" for i in infos)
            acc["unrec"] += sum(i["source"] in ("plan_fallback", "hold") for i in infos)
            acc["status"].update(str(i["status"]) for i in infos)
            acc["step"] += run.step_time[1:].tolist()
            acc["solver"] += solver_t[1:]
            acc["cpu"] += cpu[1:]
            acc["ise"].append(evaluate(run, "sum")["ISE"] if run.status == "ok" else np.nan)
            # solves the exact-Hessian continuation took over, and finished, in this run
            # (the counters start at zero with every reset)
            ch = ctrl.chain
            bounds = [ch.primary] + ([ch.screen.bound] if ch.screen is not None else [])
            acc["continued"] += sum(b.n_continued for b in bounds)
            acc["continued_ok"] += sum(b.n_continued_ok for b in bounds)
    out = {}
    first = configs[0]
    for c in configs:
        a = per[c]
        st, it = np.array(a["step"]) * 1e3, np.array(a["iter"])
        cp = np.array(a["cpu"]) * 1e3
        ise = np.array(a["ise"])
        row = {
            "steps": int(st.size + len(seeds)),
            "iter_median": float(np.median(it)), "iter_p95": float(np.percentile(it, 95)),
            "iter_max": int(it.max()), "iter_mean": float(it.mean()),
            "iter_fail": a["fail"], "retry": a["retry"], "ipopt_runs": a["ipopt"],
            "exact_fallback": a["exact"], "unrecovered": a["unrec"],
            "continued": a["continued"], "continued_ok": a["continued_ok"],
            "status": dict(a["status"].most_common()),
            "step_ms_median": float(np.median(st)), "step_ms_p95": float(np.percentile(st, 95)),
            "step_ms_max": float(st.max()),
            "p95_over_median": float(np.percentile(st, 95) / np.median(st)),
            "solver_share": float(np.sum(a["solver"]) * 1e3 / np.sum(st)),
            "cpu_ms_median": float(np.median(cp)), "cpu_ms_p95": float(np.percentile(cp, 95)),
            "cpu_p95_over_median": float(np.percentile(cp, 95) / np.median(cp)),
            "ise_mean": float(np.nanmean(ise)),
        }
        if c != first:
            ref = np.array(per[first]["ise"])
            row["ise_rel_diff_to_" + first] = float(np.nanmean(ise - ref) / np.nanmean(ref))
        out[c] = row
    return out


def print_table(case: str, rows: dict[str, dict]) -> None:
    print(f"\n{case}:")
    print(f"  {'config':14s} {'steps':>6s} {'it med':>6s} {'it p95':>6s} {'it max':>6s} "
          f"{'fail':>5s} {'retry':>5s} {'ipopt':>5s} {'unrec':>5s} {'med ms':>7s} {'p95 ms':>7s} "
          f"{'max ms':>8s} {'p95/med':>7s} {'solver':>6s} {'cpu med':>7s} {'cpu p95':>7s} "
          f"{'cpu p/m':>7s} {'ISE mean':>10s} {'dISE':>8s} {'cont':>7s}  status")
    for c, r in rows.items():
        d = next((v for k, v in r.items() if k.startswith("ise_rel_diff")), np.nan)
        print(f"  {c:14s} {r['steps']:6d} {r['iter_median']:6.1f} {r['iter_p95']:6.1f} "
              f"{r['iter_max']:6d} {r['iter_fail']:5d} {r['retry']:5d} {r['ipopt_runs']:5d} "
              f"{r['unrecovered']:5d} "
              f"{r['step_ms_median']:7.3f} {r['step_ms_p95']:7.3f} {r['step_ms_max']:8.2f} "
              f"{r['p95_over_median']:7.2f} {r['solver_share']:6.1%} {r['cpu_ms_median']:7.3f} "
              f"{r['cpu_ms_p95']:7.3f} {r['cpu_p95_over_median']:7.2f} {r['ise_mean']:10.5g} "
              f"{d:+8.1e} {r['continued_ok']:3d}/{r['continued']:<3d}  {r['status']}",
              flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=10000)
    ap.add_argument("--configs", default="default,qrqp,fatrop")
    ap.add_argument("--cases", default=",".join(CASES))
    add_output_args(ap, "bench_nmpc_cases.json")
    args = ap.parse_args(argv)
    configs, cases = args.configs.split(","), args.cases.split(",")
    bad = [c for c in configs if c not in CONFIGS] + [c for c in cases if c not in CASES]
    if bad or args.seeds < 1:
        print(f"bench_nmpc_cases: unknown {bad} or --seeds < 1; configs: {list(CONFIGS)}, "
              f"cases: {list(CASES)}", file=sys.stderr)
        return 2
    if args.first_seed < 10000:
        print("bench_nmpc_cases: --first-seed must be >= 10000 (the studies evaluate seeds "
              "below; tune on held-out seeds)", file=sys.stderr)
        return 2
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    t0 = time.perf_counter()
    table = {}
    for case in cases:
        table[case] = run_case(case, configs, seeds)
        print_table(case, table[case])
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    if True:  # the JSON: --record (committed), --out, or results/benchmarks
        write_results(output_path(args), {
            "machine": platform.platform(), "python": sys.version.split()[0],
            "casadi": ca.__version__, "seeds": seeds,
            "cases": {c: dict(zip(("plant", "case", "estimator", "params"), CASES[c],
                                  strict=True)) for c in cases},
            "configs": {c: CONFIGS[c] for c in configs}, "table": table,
            "command": "python benchmarks/bench_nmpc_cases.py " + " ".join(
                argv if argv is not None else sys.argv[1:])})
    return 0


if __name__ == "__main__":
    sys.exit(main())
