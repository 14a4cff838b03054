"""Where an NMPC step outside the solver goes, section by section, in the closed loop.

    python benchmarks/bench_nmpc_step_sections.py [--cases cstr-6.5,cart-16,quad-1]
        [--seeds 4] [--out PATH | --record]

For the cases whose step is a screening solve of ~30-50 us (``bench_nmpc_cases.CASES``; NMPC
with its defaults and the fused bookkeeping), runs the closed loop on held-out seeds 10000..
and replays each step's kept-screening path inline (:meth:`SolverChain.solve` of
``controllers/nmpc/chain.py`` as it runs when the screening plan is kept, and
``NMPC.step`` around it), with ``time.perf_counter_ns`` between the sections: the estimator's
update, the reference window, :class:`~nmpcbench.controllers.nmpc.bookkeeping.Prepare`, the
screening solve, the commit (with the finiteness and violation checks), the info dict and the
side flip, the copy of the input, the clip, and the ``Step``. A step that does not keep the
screening plan stops the script (the replay would be wrong there; none does on these cases).
Medians over steps (us); ``tight``: the same sections' tight-loop costs are in
``bench_nmpc_bookkeeping.py``. The point: which part of the step is not bookkeeping, and what
each call costs in the closed loop, right after a solve (more than in a tight loop).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np
from _results import add_output_args, output_path, write_results
from bench_nmpc_cases import CASES

from nmpcbench.core.interfaces import Step
from nmpcbench.core.simulate import controller_rng, make_problem, noise_realization
from nmpcbench.plugins.registry import create_controller, create_plant

SECTIONS = ("estimator", "reference", "prepare", "solve", "commit", "info", "u_copy", "clip",
            "step_object")
FIRST_SEED = 10000


def measure(case: str, seeds: int) -> dict[str, float]:
    """Median us per section (and ``outside``: their sum without the solve)."""
    plant_name, plant_case, estimator, params = CASES[case]
    plant = create_plant(plant_name, plant_case)
    problem = make_problem(plant)
    model = problem.model
    ctrl = create_controller("nmpc", {**params, "estimator": estimator})
    ctrl.build(problem)
    chain = ctrl.chain
    if chain._commit is None:
        raise SystemExit(f"{case}: the chain does not fuse (no screening or too large)")
    bound, now = chain.screen.bound, time.perf_counter_ns
    rec: dict[str, list[float]] = {s: [] for s in SECTIONS}

    def step(k: int, y: np.ndarray) -> Step:  # NMPC.step on the kept-screening path
        t = [now()]
        x_hat = ctrl.estimating.update(k, y, ctrl.u_prev)
        t.append(now())
        ref = problem.reference_window(k + 1, ctrl.N, now=k).ravel()
        t.append(now())
        chain._prepare(x_hat, ctrl.u_prev, ref)
        t.append(now())
        ok, _, iters = bound.run()
        t.append(now())
        commit = chain._commit
        commit[1 - chain._side]()
        kept = not np.isnan(commit.finite[0]) and not commit.violation[0] > 0.0
        t.append(now())
        if not (ok and kept and chain.screen.next):
            raise SystemExit(f"{case}: step {k} did not keep the screening plan")
        info = {"screen": "kept"}
        info.update(status="Solve_Succeeded", success=True, iter=iters, fallback=False,
                    source="primary")
        chain._side = 1 - chain._side
        chain._plan_w = chain._plans[chain._side]
        chain._plan_pos = 0
        t.append(now())
        u = commit.u.copy()
        t.append(now())
        u = np.minimum(np.maximum(u, ctrl.u_min), ctrl.u_max)
        ctrl.u_prev = u
        t.append(now())
        out = Step(u=u, x_hat=x_hat, info=info)
        t.append(now())
        for name, a, b in zip(SECTIONS, t[:-1], t[1:], strict=True):
            rec[name].append((b - a) / 1e3)
        return out

    for seed in range(FIRST_SEED, FIRST_SEED + seeds):
        ctrl.reset(controller_rng(seed))
        W, V = noise_realization(plant, seed, problem.n_steps)
        x = plant.x0.copy()
        for k in range(problem.n_steps):
            y = np.asarray(model.H(x, V[k])).ravel()
            st = step(k, y) if k else ctrl.step(k, y)  # (the first: CasADi's setup)
            x = np.asarray(model.F(x, st.u, W[k])).ravel()
    row = {s: float(np.median(v)) for s, v in rec.items()}
    row["outside"] = sum(v for s, v in row.items() if s != "solve")
    row["bookkeeping"] = row["prepare"] + row["commit"] + row["info"] + row["u_copy"]
    row["share_bound"] = row["solve"] / (row["solve"] + row["outside"] - row["bookkeeping"])
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="cstr-6.5,cstr-15,cart-16,quad-1")
    ap.add_argument("--seeds", type=int, default=4)
    add_output_args(ap, "bench_nmpc_step_sections.json")
    args = ap.parse_args(argv)
    result: dict = {"machine": platform.platform(), "python": sys.version.split()[0],
                    "first_seed": FIRST_SEED, "seeds": args.seeds,
                    "unit": "us per step (median, perf_counter)",
                    "share_bound": "solve / (the step without prepare, commit, info and the "
                                   "input's copy): the share with free bookkeeping",
                    "cases": {}}
    print(f"{'case':10s}" + "".join(f"{s[:9]:>10s}" for s in SECTIONS)
          + f"{'outside':>9s}{'bound':>7s}")
    for case in args.cases.split(","):
        row = result["cases"][case] = measure(case, args.seeds)
        print(f"{case:10s}" + "".join(f"{row[s]:10.2f}" for s in SECTIONS)
              + f"{row['outside']:9.1f}{row['share_bound']:7.2f}", flush=True)
    result["command"] = "python benchmarks/bench_nmpc_step_sections.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
