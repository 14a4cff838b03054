"""NMPC solver comparison: closed-loop criteria, failures and step times of every solver on the
five NMPC cases of the Table 5 study, paired by seed against IPOPT. Picks the default solver.

    python benchmarks/bench_nmpc_solvers.py [--seeds 100] [--retry ipopt|none]
        [--solvers ipopt,sqp-qrqp,...] [--cases cstr-6.5,...]
        [--out PATH | --record]

Cases (the plant defaults of ``studies/paper_table5.toml``): CSTR 6.5 min and 15 min with the
EKF, cart and spring 16 s with the EKF, quadrotor case 1 with the true state, quadrotor case 2
with the EKF. Seeds 0..S-1; run i of every solver sees the same noise (common random numbers).
The solvers run interleaved (for each seed, every solver in turn), so the step times of one
seed are taken under the same machine load; still, compare times as ratios within one run of
this script, and re-run it on a quiet machine for absolute numbers (the command above).

Per case and solver:
- ``success``: runs classified ``success`` (:mod:`nmpcbench.core.outcome`); ``finite``: runs
  with finite criteria;
- ISE (``sum`` convention, Table 5's): mean and median over finite runs; the paired difference
  to IPOPT over seeds where both are finite: mean, 95 % BCa bootstrap interval
  (``scipy.stats.bootstrap``, 2000 resamples, fixed seed) and the mean relative to IPOPT's
  mean ISE;
- per run (means over seeds): steps where the primary solver failed (``primary_fail``), and
  where the applied input came from the IPOPT retry (``ipopt_fallback``), the last plan
  (``plan_fallback``) or holding u(k-1) (``hold``);
- step time of ``controller.step`` (estimator included): median and 95th percentile over all
  steps but the first of every run (the first includes CasADi's first-call setup), ms.

"The same closed-loop criteria as IPOPT" (:data:`REL_TOL`): on every case, the solver has at
least IPOPT's success count and IPOPT's number of finite runs, and the paired mean ISE
difference to IPOPT either has a bootstrap interval that contains 0 or is within
``REL_TOL`` of IPOPT's mean ISE. "No more solver failures than IPOPT": the steps whose input
came from no converged solve (``plan_fallback + hold``, after the IPOPT retry) are at most
IPOPT's on every case. The default is the fastest solver that meets both on all five cases,
by the geometric mean over the cases of its median step time relative to IPOPT's.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import casadi as ca
import numpy as np
from _results import add_output_args, output_path, write_results
from scipy import stats

from nmpcbench.controllers.nmpc.chain import SOURCES
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = {  # label: (plant, case, estimator)
    "cstr-6.5": ("cstr", "6.5min", "ekf"),
    "cstr-15": ("cstr", "15min", "ekf"),
    "cart-16": ("cart_spring", "16s", "ekf"),
    "quad-1": ("quadrotor", "case1", "true"),
    "quad-2": ("quadrotor", "case2", "ekf"),
}
SOLVERS = {  # label: NMPC parameters
    "ipopt": {"solver": "ipopt"},
    "sqp-qrqp": {"solver": "sqp", "qp_solver": "qrqp"},
    "sqp-hpipm": {"solver": "sqp", "qp_solver": "hpipm"},
    "rti-qrqp": {"solver": "rti", "qp_solver": "qrqp"},
    "rti-hpipm": {"solver": "rti", "qp_solver": "hpipm"},
    "fatrop": {"solver": "fatrop"},
}
# not in the default list (``--solvers`` adds them): osqp needs a convex QP, and the exact
# Hessian is indefinite on the quadrotor (solvers.py), where its solves fail and fall back;
# qpoases works everywhere but is the slowest QP here (and prints a banner per build)
OPTIONAL = {"sqp-osqp": {"solver": "sqp", "qp_solver": "osqp"},
            "sqp-qpoases": {"solver": "sqp", "qp_solver": "qpoases"}}
REL_TOL = 0.005  # |paired mean ISE difference| / IPOPT's mean ISE that still counts as equal
CRITERION = (
    "same closed-loop criteria as IPOPT on a case: success count >= IPOPT's, finite runs >= "
    "IPOPT's, and the paired mean ISE difference to IPOPT has a 95 % BCa bootstrap interval "
    f"containing 0 or is within {REL_TOL:.1%} of IPOPT's mean ISE; no more solver failures: "
    "steps with no converged solve (plan_fallback + hold, after the IPOPT retry) per run <= "
    "IPOPT's; the default is the fastest solver meeting both on every case (geometric mean "
    "over cases of the median step time relative to IPOPT)")


def run_one(case: str, solver: str, seed: int, retry: str) -> dict:
    name, plant_case, est = CASES[case]
    plant = create_plant(name, plant_case)
    params = {**{**SOLVERS, **OPTIONAL}[solver], "estimator": est, "retry": retry}
    run = simulate(plant, create_controller("nmpc", params), seed)
    ise = evaluate(run, "sum")["ISE"] if run.status == "ok" else float("nan")
    src = [i["source"] for i in run.info]
    return {"ise": ise, "outcome": classify(run, plant),
            "primary_fail": sum(bool(i["fallback"]) for i in run.info),
            **{s: src.count(s) for s in SOURCES if s != "primary"},
            "step_ms": (run.step_time[1:] * 1e3).tolist()}


def bootstrap_mean(d: np.ndarray) -> tuple[float, float]:
    """95 % BCa interval of the mean of paired differences ``d``."""
    if d.size < 2:
        return float("nan"), float("nan")
    if np.ptp(d) == 0:
        return float(d[0]), float(d[0])
    res = stats.bootstrap((d,), np.mean, n_resamples=2000, method="BCa",
                          random_state=np.random.default_rng(0))
    lo, hi = res.confidence_interval
    return float(lo), float(hi)


def summarize(runs: dict[str, list[dict]]) -> dict[str, dict]:
    """Per solver of one case: the statistics of the module docstring."""
    ref = np.array([r["ise"] for r in runs["ipopt"]]) if "ipopt" in runs else None
    out = {}
    for solver, rs in runs.items():
        ise = np.array([r["ise"] for r in rs])
        fin = np.isfinite(ise)
        times = np.concatenate([r["step_ms"] for r in rs])
        row = {
            "runs": len(rs), "success": sum(r["outcome"] == "success" for r in rs),
            "finite": int(fin.sum()),
            "outcomes": {o: sum(r["outcome"] == o for r in rs)
                         for o in sorted({r["outcome"] for r in rs})},
            "ise_mean": float(np.mean(ise[fin])) if fin.any() else float("nan"),
            "ise_median": float(np.median(ise[fin])) if fin.any() else float("nan"),
            "per_run": {k: float(np.mean([r[k] for r in rs]))
                        for k in ("primary_fail", "ipopt_fallback", "plan_fallback", "hold")},
            "step_ms_median": float(np.median(times)), "step_ms_p95": float(np.percentile(
                times, 95)),
        }
        if ref is not None:
            both = fin & np.isfinite(ref)
            d = ise[both] - ref[both]
            lo, hi = bootstrap_mean(d)
            mean_ref = float(np.mean(ref[both])) if both.any() else float("nan")
            row["diff_to_ipopt"] = {
                "pairs": int(both.sum()), "mean": float(np.mean(d)) if d.size else float("nan"),
                "ci95": [lo, hi], "max_abs": float(np.max(np.abs(d))) if d.size else float("nan"),
                "rel_mean": float(np.mean(d) / mean_ref) if d.size else float("nan"),
            }
        out[solver] = row
    return out


def same_as_ipopt(row: dict, ipopt: dict) -> tuple[bool, str]:
    """The criterion of the module docstring, and the reason when it fails."""
    if row["success"] < ipopt["success"]:
        return False, f"success {row['success']} < IPOPT's {ipopt['success']}"
    if row["finite"] < ipopt["finite"]:
        return False, f"finite runs {row['finite']} < IPOPT's {ipopt['finite']}"
    d = row["diff_to_ipopt"]
    lo, hi = d["ci95"]
    if not (lo <= 0 <= hi or abs(d["rel_mean"]) <= REL_TOL):
        return False, (f"paired mean ISE difference {d['mean']:.3g} ({d['rel_mean']:+.2%}), "
                       f"95 % CI [{lo:.3g}, {hi:.3g}]")
    unrec = row["per_run"]["plan_fallback"] + row["per_run"]["hold"]
    unrec_ref = ipopt["per_run"]["plan_fallback"] + ipopt["per_run"]["hold"]
    if unrec > unrec_ref:
        return False, f"unrecovered failures {unrec:.3g} per run > IPOPT's {unrec_ref:.3g}"
    return True, ""


def choose(table: dict[str, dict[str, dict]]) -> dict:
    """Which solvers qualify on every case, their speed relative to IPOPT, the default."""
    solvers = [s for s in next(iter(table.values())) if s != "ipopt"]
    verdict = {}
    for s in solvers:
        reasons = {c: same_as_ipopt(rows[s], rows["ipopt"])[1] for c, rows in table.items()}
        ratio = np.exp(np.mean([np.log(rows[s]["step_ms_median"] / rows["ipopt"][
            "step_ms_median"]) for rows in table.values()]))
        verdict[s] = {"qualifies": not any(reasons.values()),
                      "why_not": {c: r for c, r in reasons.items() if r},
                      "time_vs_ipopt": float(ratio)}
    ok = [s for s in solvers if verdict[s]["qualifies"]]
    best = min(ok, key=lambda s: verdict[s]["time_vs_ipopt"]) if ok else "ipopt"
    return {"criterion": CRITERION, "rel_tol": REL_TOL, "solvers": verdict, "default": best}


def print_table(case: str, rows: dict[str, dict]) -> None:
    print(f"\n{case}: {next(iter(rows.values()))['runs']} seeds, ISE (sum convention)")
    print(f"  {'solver':12s} {'succ':>5s} {'fin':>4s} {'ISE mean':>11s} {'ISE median':>11s} "
          f"{'dISE mean':>10s} {'95% CI':>22s} {'rel':>8s} {'fail/run':>8s} {'ipopt':>6s} "
          f"{'plan':>6s} {'hold':>6s} {'med ms':>7s} {'p95 ms':>7s}")
    for s, r in rows.items():
        d = r.get("diff_to_ipopt", {})
        ci = d.get("ci95", [np.nan, np.nan])
        pr = r["per_run"]
        print(f"  {s:12s} {r['success']:5d} {r['finite']:4d} {r['ise_mean']:11.5g} "
              f"{r['ise_median']:11.5g} {d.get('mean', np.nan):10.3g} "
              f"[{ci[0]:9.3g},{ci[1]:9.3g}] {d.get('rel_mean', np.nan):+8.2%} "
              f"{pr['primary_fail']:8.3g} {pr['ipopt_fallback']:6.3g} {pr['plan_fallback']:6.3g} "
              f"{pr['hold']:6.3g} {r['step_ms_median']:7.3f} {r['step_ms_p95']:7.3f}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--retry", choices=["ipopt", "none"], default="ipopt")
    ap.add_argument("--solvers", default=",".join(SOLVERS))
    ap.add_argument("--cases", default=",".join(CASES))
    add_output_args(ap, "bench_nmpc_solvers.json")
    args = ap.parse_args(argv)
    solvers, cases = args.solvers.split(","), args.cases.split(",")
    if "ipopt" not in solvers:
        solvers.insert(0, "ipopt")
    t0 = time.perf_counter()
    table = {}
    for case in cases:
        runs: dict[str, list[dict]] = {s: [] for s in solvers}
        for seed in range(args.seeds):  # interleaved: every solver on this seed, in turn
            for s in solvers:
                runs[s].append(run_one(case, s, seed, args.retry))
        table[case] = summarize(runs)
        print_table(case, table[case])
    choice = choose(table)
    print("\nQualifies (same criteria as IPOPT and no more unrecovered failures, every case), "
          "median step time relative to IPOPT (geometric mean over cases):")
    for s, v in choice["solvers"].items():
        why = "; ".join(f"{c}: {r}" for c, r in v["why_not"].items())
        print(f"  {s:12s} {'yes' if v['qualifies'] else 'no ':3s} x{v['time_vs_ipopt']:.3f}  {why}")
    print(f"default: {choice['default']}   ({time.perf_counter() - t0:.0f} s)")
    result = {"machine": platform.platform(), "python": sys.version.split()[0],
              "casadi": ca.__version__, "seeds": args.seeds, "retry": args.retry,
              "cases": {c: dict(zip(("plant", "case", "estimator"), CASES[c], strict=True))
                        for c in cases},
              "solvers": {s: {**SOLVERS, **OPTIONAL}[s] for s in solvers},
              "table": table, "choice": choice,
              "command": "python benchmarks/bench_nmpc_solvers.py " + " ".join(
                  argv if argv is not None else sys.argv[1:])}
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
