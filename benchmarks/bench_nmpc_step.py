"""Where an NMPC+EKF step's time goes on the CSTR, now and at an earlier commit, interleaved.

    python benchmarks/bench_nmpc_step.py [--before REF] [--rounds 5] [--seeds 4]
        [--solvers ipopt,sqp-qrqp,...] [--out PATH | --record]

Each round runs the closed loop (CSTR 6.5 min, EKF, ``--seeds`` seeds) once with this checkout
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
remainders. Run on a quiet machine for absolute numbers; the before/after ratio is measured
side by side either way.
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

HERE = Path(__file__).parent
ROOT = HERE.parent
PARTS = ("estimator", "solver", "stats", "rest", "total")
SOLVERS = {"ipopt": {"solver": "ipopt"}, "sqp-qrqp": {"solver": "sqp", "qp_solver": "qrqp"},
           "sqp-hpipm": {"solver": "sqp", "qp_solver": "hpipm"},
           "rti-qrqp": {"solver": "rti", "qp_solver": "qrqp"}}


class _Timed:
    """Stands in for a Buffered solver: times its evaluation and stats separately."""

    def __init__(self, buffered, clock: dict) -> None:
        self._b, self._clock = buffered, clock

    def __getattr__(self, name):
        return getattr(self._b, name)

    def __call__(self) -> None:
        t = time.perf_counter()
        try:
            self._b()
        finally:
            self._clock["solver"] += time.perf_counter() - t

    def call(self, *args):  # the older controller: copy the arguments (rest), then evaluate
        for view, a in zip(self._b._in_views, args, strict=True):
            view[...] = np.reshape(a, view.shape)
        self()
        return self._b._out_views

    def stats(self) -> dict:
        t = time.perf_counter()
        try:
            return self._b.stats()
        finally:
            self._clock["stats"] += time.perf_counter() - t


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
        t = time.perf_counter()
        try:
            return update(*args)
        finally:
            clock["estimator"] += time.perf_counter() - t

    est.update = timed_update
    if hasattr(ctrl, "chain"):  # this version: the solver chain holds the buffers
        chain = ctrl.chain
        bounds = [chain.primary, chain.retry, getattr(getattr(chain, "screen", None), "bound",
                                                      None)]
        bounds += [getattr(b, "then", None) for b in bounds]  # their continuations
        for b in bounds:  # primary, IPOPT retry and the screening solve (where present)
            if b is not None:
                b.buffered = _Timed(b.buffered, clock)
    else:  # before the chain: the controller called its Buffered solver itself
        ctrl._solve = _Timed(ctrl._solve, clock)


def measure(solver: str, seeds: int) -> dict[str, list[float]]:
    """Per-step parts (us) of NMPC+EKF on the CSTR 6.5 min for ``seeds`` runs."""
    from nmpcbench.core.simulate import controller_rng, make_problem, noise_realization
    from nmpcbench.plugins.registry import create_controller, create_plant

    plant = create_plant("cstr", "6.5min")
    problem = make_problem(plant)
    model = problem.model
    parts: dict[str, list[float]] = {p: [] for p in PARTS}
    for seed in range(seeds):
        ctrl = create_controller("nmpc", {**SOLVERS[solver], "estimator": "ekf"})
        _start(ctrl, problem, controller_rng(seed))
        clock = dict.fromkeys(PARTS, 0.0)
        _instrument(ctrl, clock)
        W, V = noise_realization(plant, seed, problem.n_steps)
        x = plant.x0.copy()
        for k in range(problem.n_steps):
            y = np.asarray(model.H(x, V[k])).ravel()
            for p in PARTS:
                clock[p] = 0.0
            t = time.perf_counter()
            st = ctrl.step(k, y)
            clock["total"] = time.perf_counter() - t
            clock["rest"] = clock["total"] - clock["estimator"] - clock["solver"] - clock["stats"]
            if k:
                for p in PARTS:
                    parts[p].append(clock[p] * 1e6)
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


def _child(pkg: Path | None, solver: str, seeds: int) -> dict[str, list[float]]:
    env = dict(os.environ)
    if pkg is not None:
        env["PYTHONPATH"] = str(pkg)
    out = subprocess.run([sys.executable, __file__, "--child", solver, "--seeds", str(seeds)],
                         check=True, capture_output=True, text=True, env=env).stdout
    return json.loads(out.splitlines()[-1])


def _summary(parts: dict[str, list[float]]) -> dict[str, float]:
    return {p: float(np.median(v)) for p, v in parts.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="git commit to compare with (e.g. the merge base)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--solvers", default="ipopt,sqp-qrqp,sqp-hpipm,rti-qrqp")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    add_output_args(ap, "bench_nmpc_step.json")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.child, args.seeds)))
        return 0
    versions = ["now"] + (["before"] if args.before else [])
    result = {"machine": platform.platform(), "python": sys.version.split()[0],
              "case": "cstr 6.5min, estimator ekf", "before": args.before,
              "rounds": args.rounds, "seeds": args.seeds, "unit": "us per step (median)",
              "solvers": {}}
    with tempfile.TemporaryDirectory() as tmp:
        pkg = {"now": None, "before": _export(args.before, Path(tmp)) if args.before else None}
        for solver in args.solvers.split(","):
            pooled: dict[str, dict[str, list[float]]] = {v: {p: [] for p in PARTS}
                                                          for v in versions}
            for r in range(args.rounds):
                for v in versions if r % 2 == 0 else versions[::-1]:
                    for p, vals in _child(pkg[v], solver, args.seeds).items():
                        pooled[v][p] += vals
            rows = {v: _summary(pooled[v]) for v in versions}
            if args.before:
                rows["ratio_before_over_now"] = {
                    p: rows["before"][p] / rows["now"][p] if rows["now"][p] > 0 else None
                    for p in PARTS}
            result["solvers"][solver] = rows
            print(f"\n{solver}: median us per step ({args.rounds} rounds x {args.seeds} runs)")
            print("  " + f"{'':8s}" + "".join(f"{p:>11s}" for p in PARTS))
            for v in versions:
                print("  " + f"{v:8s}" + "".join(f"{rows[v][p]:11.1f}" for p in PARTS))
            if args.before:
                print("  " + f"{'ratio':8s}" + "".join(
                    f"{r:11.2f}" if r is not None else f"{'-':>11s}"
                    for r in rows["ratio_before_over_now"].values()), flush=True)
    result["command"] = "python benchmarks/bench_nmpc_step.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
