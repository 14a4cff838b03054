"""The NMPC chain's bookkeeping, the numpy path against the fused Functions, by problem size.

    python benchmarks/bench_nmpc_bookkeeping.py [--cases cstr-6.5,...] [--long 200,400]
        [--reps 5] [--calls 2000] [--out PATH | --record]

For each case of ``bench_nmpc_cases.CASES`` (its study horizon) and the non-minimum-phase
quadruple tank with the horizons of ``--long``, builds NMPC with its defaults and times, in one
process and alternating, the two halves of the bookkeeping around a screening solve with both
paths of :class:`~nmpcbench.controllers.nmpc.chain.SolverChain`:

- ``prepare``: step 1, the initial stage, rates and parameters of the primary solver and the
  screening solver's gathers (numpy: ``_prepare`` and ``Screening.gather``; fused:
  :class:`~nmpcbench.controllers.nmpc.bookkeeping.Prepare`);
- ``commit``: the violation, the lifted plan, the next warm start and the plan's first input
  (numpy: ``violates``, ``lift``, ``_accept``, ``_apply``; fused: a
  :class:`~nmpcbench.controllers.nmpc.bookkeeping.Commit` and the side flip).

Times are the thread's CPU time per call (us), the best of ``--reps`` repetitions of
``--calls`` calls (a tight loop: in the closed loop, right after a solve, every call costs more,
the numpy path's most). ``ratio``: fused / numpy; :data:`.bookkeeping.MAX_FUSED_VARS` is set
where the sum of the two crosses 1.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

from _results import add_output_args, output_path, write_results
from bench_nmpc_cases import CASES

from nmpcbench.controllers.nmpc.chain import SolverChain
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant


def _pair(bound):
    return bound.solver if bound.then is None else (bound.solver, bound.then.solver)


def _time(fn, reps: int, calls: int) -> float:
    fn()
    best = []
    for _ in range(reps):
        t = time.thread_time()
        for _ in range(calls):
            fn()
        best.append((time.thread_time() - t) / calls * 1e6)
    return min(best)


def measure(plant_name: str, case: str, params: dict, reps: int, calls: int) -> dict:
    """us per call of both halves with both paths, and n_var."""
    plant = create_plant(plant_name, case)
    ctrl = create_controller("nmpc", {**params, "estimator": "true"})
    ClosedLoop(plant, ctrl)  # builds it
    fused = ctrl.chain
    if fused._commit is None:  # (past MAX_FUSED_VARS: the chain chose numpy; fuse it here)
        fused = SolverChain(ctrl.ocp, _pair(fused.primary), None, "plan", True, fused._cold,
                            (fused.screen.sc, _pair(fused.screen.bound)), fused.tol, fused=True)
    plain = SolverChain(ctrl.ocp, _pair(fused.primary), None, "plan", True, fused._cold,
                        (fused.screen.sc, _pair(fused.screen.bound)), fused.tol, fused=False)
    ocp, problem = ctrl.ocp, ctrl.problem
    n = ocp.nz - ocp.u_idx.shape[1]
    x_hat, u = plant.x_hat0[:n].astype(float), plant.u0.copy()
    ref = problem.reference_window(1, ocp.N).ravel()
    sc = plain.screen

    def numpy_prepare() -> None:
        plain._prepare(x_hat, u, ref)
        sc.gather(plain.primary.inp)

    def numpy_commit() -> None:
        sc.violates()
        sc.lift()
        plain._accept(sc.x, sc.lam_x, sc.lam_g)
        plain._apply(True, {}, u)

    def fused_prepare() -> None:
        fused._prepare(x_hat, u, ref)

    def fused_commit() -> None:
        commit = fused._commit
        commit[1 - fused._side]()
        _ = commit.violation[0] > 0.0
        fused._side = 1 - fused._side
        fused._plan_w = fused._plans[fused._side]
        commit.u.copy()

    row: dict = {"n_var": int(ocp.n_var), "horizon": int(ocp.N)}
    for part, a, b in (("prepare", numpy_prepare, fused_prepare),
                       ("commit", numpy_commit, fused_commit)):
        t_np, t_fu = [], []
        for _ in range(2):  # alternating
            t_np.append(_time(a, reps, calls))
            t_fu.append(_time(b, reps, calls))
        row[part] = {"numpy": min(t_np), "fused": min(t_fu)}
    row["ratio"] = ((row["prepare"]["fused"] + row["commit"]["fused"])
                    / (row["prepare"]["numpy"] + row["commit"]["numpy"]))
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--long", default="200,400",
                    help="horizons of the non-minimum-phase tank beyond the shipped 80")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--calls", type=int, default=2000)
    add_output_args(ap, "bench_nmpc_bookkeeping.json")
    args = ap.parse_args(argv)
    runs = [(c, *CASES[c][:2], CASES[c][3]) for c in args.cases.split(",")]
    runs += [(f"qt-nonmin-{h}", "quadruple_tank", "nonminphase", {"horizon": int(h)})
             for h in args.long.split(",") if h]
    result: dict = {"machine": platform.platform(), "python": sys.version.split()[0],
                    "unit": "us per call (thread CPU time, best of reps)", "cases": {}}
    print(f"{'case':18s}{'n_var':>7s}{'prep np':>9s}{'fused':>8s}{'commit np':>11s}"
          f"{'fused':>8s}{'ratio':>8s}")
    for label, plant, case, params in runs:
        row = measure(plant, case, params, args.reps, args.calls)
        result["cases"][label] = row
        print(f"{label:18s}{row['n_var']:7d}{row['prepare']['numpy']:9.2f}"
              f"{row['prepare']['fused']:8.2f}{row['commit']['numpy']:11.2f}"
              f"{row['commit']['fused']:8.2f}{row['ratio']:8.2f}", flush=True)
    result["command"] = "python benchmarks/bench_nmpc_bookkeeping.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
