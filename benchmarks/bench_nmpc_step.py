"""Where an NMPC step's time goes, per shipped case, now and at an earlier commit, interleaved.

    python benchmarks/bench_nmpc_step.py [--before REF] [--rounds 3] [--seeds 2]
        [--cases cstr-6.5,quad-1,...] [--solvers default,ipopt,sqp-qrqp,...] [--clock cpu]
        [--out PATH | --record]

Cases: those of ``bench_nmpc_cases.py`` (:data:`bench_nmpc_cases.CASES`: the plant, its case,
the estimator -- the EKF, or the true state on quadrotor case 1 -- and the study's NMPC
parameters), on held-out seeds 10000.. (the studies evaluate seeds 0..~6000). Solvers
(``--solvers``, :data:`SOLVERS`): ``default`` is the controller's defaults, ``study`` those
and the solver ``studies/benchmarks.toml`` sets (:data:`bench_nmpc_cases.STUDY_PARAMS`: fatrop
on the swing-up, the non-minimum-phase tank and the unstable bioreactor), the others override
the defaults. Each round runs the closed loop (``--seeds`` seeds) once with this checkout
and, if ``--before`` is given, once with the code of that git commit (exported with ``git
archive`` into a temporary directory and imported through ``PYTHONPATH`` in a subprocess), in
alternating order, so both see the same machine load. Per step, the controller's ``step`` is
split into:

- ``estimator``: ``estimator.update`` (EKF: prediction and measurement update);
- ``solver``: the solvers' evaluation alone (``Function.buffer`` eval; the NLP solves: the
  screening solve without the plant's constraints, the full problem, the IPOPT retry);
- ``stats``: reading the solver's statistics (status, iterations);
- ``rest``: everything else in ``step`` (reference window, initial stage, warm start,
  argument copies, acceptance, shifting, the applied input, the info dict).

Medians per part over all steps but the first of every run, in microseconds, and the total's
median; the median of each part is not additive, so ``rest`` is the median of the per-step
remainders. ``share``: the solver's share of the step, the median over steps of ``solver /
total`` (robust to the preemption of a loaded machine, which inflates single steps). Run on a
quiet machine for absolute numbers; the before/after ratio is measured side by side either way.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _results import add_output_args, output_path, write_results
from bench_nmpc_cases import CASES, STUDY_PARAMS

HERE = Path(__file__).parent
ROOT = HERE.parent
PARTS = ("estimator", "solver", "stats", "rest", "total")
COLUMNS = (*PARTS, "share")
FIRST_SEED = 10000
CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}
_now = time.perf_counter  # the child's clock (--clock)
SOLVERS = {"default": {}, "study": {},  # study: the defaults and STUDY_PARAMS (fatrop on three)
           "ipopt": {"solver": "ipopt"},
           "sqp-qrqp": {"solver": "sqp", "qp_solver": "qrqp"},
           "sqp-hpipm": {"solver": "sqp", "qp_solver": "hpipm"},
           "rti-qrqp": {"solver": "rti", "qp_solver": "qrqp"}}


class _Timed:
    """Stands in for a Buffered solver: times its evaluation and stats separately."""

    def __init__(self, buffered, clock: dict) -> None:
        self._b, self._clock = buffered, clock

    def __getattr__(self, name):
        return getattr(self._b, name)

    def __call__(self) -> None:
        t = _now()
        try:
            self._b()
        finally:
            self._clock["solver"] += _now() - t

    def call(self, *args):  # the older controller: copy the arguments (rest), then evaluate
        for view, a in zip(self._b._in_views, args, strict=True):
            view[...] = np.reshape(a, view.shape)
        self()
        return self._b._out_views

    def stats(self) -> dict:
        t = _now()
        try:
            return self._b.stats()
        finally:
            self._clock["stats"] += _now() - t


def _start(ctrl, problem, rng) -> None:
    """Build and reset (this version) or the one reset of versions before build/reset."""
    if hasattr(ctrl, "build"):
        ctrl.build(problem)
        ctrl.reset(rng)
    else:
        ctrl.reset(problem.model, problem, rng)


def _instrument(ctrl, clock: dict) -> None:
    est = ctrl.estimating.estimator if hasattr(ctrl, "estimating") else ctrl.estimator
    update = est.update

    def timed_update(*args):
        t = _now()
        try:
            return update(*args)
        finally:
            clock["estimator"] += _now() - t

    est.update = timed_update
    if hasattr(ctrl, "chain"):  # this version: the solver chain holds the buffers
        chain = ctrl.chain
        retries = getattr(chain, "retries", None) or [chain.retry]
        bounds = [chain.primary, *retries,
                  getattr(getattr(chain, "screen", None), "bound", None)]
        bounds += [getattr(b, "then", None) for b in bounds]  # their continuations
        for b in bounds:  # primary, the retries, the screening solve (where present)
            if b is not None:
                b.buffered = _Timed(b.buffered, clock)
    else:  # before the chain: the controller called its Buffered solver itself
        ctrl._solve = _Timed(ctrl._solve, clock)


def measure(case: str, solver: str, seeds: int) -> dict[str, list[float]]:
    """Per-step parts (us) of NMPC on ``case`` (a label of ``CASES``) for ``seeds`` runs."""
    from nmpcbench.core.simulate import controller_rng, make_problem, noise_realization
    from nmpcbench.plugins.registry import create_controller, create_plant

    plant_name, plant_case, estimator, params = CASES[case]
    plant = create_plant(plant_name, plant_case)
    problem = make_problem(plant)
    model = problem.model
    parts: dict[str, list[float]] = {p: [] for p in COLUMNS}
    for seed in range(FIRST_SEED, FIRST_SEED + seeds):
        study = STUDY_PARAMS.get(case, {}) if solver == "study" else {}
        ctrl = create_controller("nmpc", {**params, **SOLVERS[solver], **study,
                                          "estimator": estimator})
        _start(ctrl, problem, controller_rng(seed))
        clock = dict.fromkeys(PARTS, 0.0)
        _instrument(ctrl, clock)
        W, V = noise_realization(plant, seed, problem.n_steps)
        x = plant.x0.copy()
        for k in range(problem.n_steps):
            y = np.asarray(model.H(x, V[k])).ravel()
            for p in PARTS:
                clock[p] = 0.0
            t = _now()
            st = ctrl.step(k, y)
            clock["total"] = _now() - t
            clock["rest"] = clock["total"] - clock["estimator"] - clock["solver"] - clock["stats"]
            if k:
                for p in PARTS:
                    parts[p].append(clock[p] * 1e6)
                parts["share"].append(clock["solver"] / clock["total"])
            x = np.asarray(model.F(x, st.u, W[k])).ravel()
    return parts


def _export(ref: str, into: Path) -> Path:
    """The package of commit ``ref`` laid out for import as ``nmpcbench`` (the installed
    mapping plants/ -> nmpcbench.plants, controllers/ -> nmpcbench.controllers)."""
    src = into / "src"
    src.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "nmpcbench",
                              "controllers", "plants"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    pkg = into / "pkg"
    (pkg).mkdir()
    os.replace(src / "nmpcbench", pkg / "nmpcbench")
    os.replace(src / "controllers", pkg / "nmpcbench" / "controllers")
    os.replace(src / "plants", pkg / "nmpcbench" / "plants")
    return pkg


def _child(pkg: Path | None, case: str, solver: str, seeds: int,
           clock: str) -> dict[str, list[float]]:
    env = dict(os.environ)
    if pkg is not None:
        env["PYTHONPATH"] = str(pkg)
    out = subprocess.run([sys.executable, __file__, "--child", f"{case}:{solver}", "--seeds",
                          str(seeds), "--clock", clock], check=True, capture_output=True, text=True,
                         env=env).stdout
    return json.loads(out.splitlines()[-1])


def _summary(parts: dict[str, list[float]]) -> dict[str, float]:
    return {p: float(np.median(v)) for p, v in parts.items()}


def _row(name: str, row: dict[str, float | None], fmt: str) -> str:
    """One table line: the parts in ``fmt``, the share (a fraction) with two decimals."""
    return "  " + f"{name:8s}" + "".join(
        f"{'-':>9s}" if row[p] is None else f"{row[p]:9.2f}" if p == "share"
        else f"{row[p]:{fmt}}" for p in COLUMNS)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="git commit to compare with (e.g. the merge base)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--cases", default=",".join(CASES),
                    help=f"labels of bench_nmpc_cases.CASES (default: all: {','.join(CASES)})")
    ap.add_argument("--solvers", default="default",
                    help=f"configurations of SOLVERS ({','.join(SOLVERS)}; default: default)")
    ap.add_argument("--clock", choices=CLOCKS, default="wall",
                    help="wall: time.perf_counter; cpu: the thread's CPU time "
                         "(time.thread_time), which a loaded machine's preemption does not "
                         "inflate (its calls cost ~0.5 us each, charged to the step)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    add_output_args(ap, "bench_nmpc_step.json")
    args = ap.parse_args(argv)
    if args.child:
        case, solver = args.child.split(":")
        global _now
        _now = CLOCKS[args.clock]
        print(json.dumps(measure(case, solver, args.seeds)))
        return 0
    cases, solvers = args.cases.split(","), args.solvers.split(",")
    for name, known in ((cases, CASES), (solvers, SOLVERS)):
        unknown = sorted(set(name) - set(known))
        if unknown:
            ap.error(f"unknown {', '.join(unknown)}; known: {', '.join(known)}")
    versions = ["now"] + (["before"] if args.before else [])
    result = {"machine": platform.platform(), "python": sys.version.split()[0],
              "before": args.before, "rounds": args.rounds, "seeds": args.seeds,
              "first_seed": FIRST_SEED, "clock": args.clock,
              "unit": "us per step (median); share: median over steps of solver / total",
              "cases": {}}
    summary = []
    with tempfile.TemporaryDirectory() as tmp:
        pkg = {"now": None, "before": _export(args.before, Path(tmp)) if args.before else None}
        for case in cases:
            for solver in solvers:
                pooled = {v: {p: [] for p in COLUMNS} for v in versions}
                for r in range(args.rounds):
                    for v in versions if r % 2 == 0 else versions[::-1]:
                        for p, vals in _child(pkg[v], case, solver, args.seeds, args.clock).items():
                            pooled[v][p] += vals
                rows: dict[str, dict[str, float | None]] = {
                    v: _summary(pooled[v]) for v in versions}
                if args.before:
                    rows["ratio_before_over_now"] = {
                        p: rows["before"][p] / rows["now"][p] if rows["now"][p] else None
                        for p in COLUMNS}
                result["cases"].setdefault(case, {})[solver] = rows
                print(f"\n{case}, {solver}: median us per step ({args.rounds} rounds x "
                      f"{args.seeds} runs)")
                print("  " + f"{'':8s}" + "".join(f"{p:>9s}" for p in COLUMNS))
                for v in versions:
                    print(_row(v, rows[v], "9.1f"))
                if args.before:
                    print(_row("ratio", rows["ratio_before_over_now"], "9.2f"), flush=True)
                summary.append((case, solver, rows))
    print("\nsolver share of the step and the step's median (us)")
    head = "".join(f"{f'share {v}':>14s}{f'step {v}':>12s}" for v in versions)
    print(f"  {'case':16s}{'solver':10s}{head}")
    for case, solver, rows in summary:
        cells = "".join(f"{rows[v]['share']:14.2f}{rows[v]['total']:12.1f}" for v in versions)
        print(f"  {case:16s}{solver:10s}{cells}")
    result["command"] = "python benchmarks/bench_nmpc_step.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
