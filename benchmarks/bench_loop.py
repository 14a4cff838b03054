"""Per-step overhead of the closed loop itself (everything but the controller's step).

A trivial controller (returns u0) runs in :class:`nmpcbench.core.simulate.ClosedLoop`, whose
true plant F and measurement H are buffered CasADi evaluations, and in a copy of the previous
loop body (``previous_loop`` below: F and H as ordinary CasADi calls, ``np.clip``, three
reductions for the divergence check), interleaved run by run in one process. Overhead per step
= (run wall time - the controller's step times) / steps. Also: the cost of one run of a built
loop (``run``) against building and running (``simulate``) for a CSTR MPPI.

Prints the numbers and writes ``results/benchmarks/bench_loop.json`` (``--out PATH``; the
committed ``benchmarks/results/bench_loop.json`` only with ``--record``).

    python benchmarks/bench_loop.py [--runs 40]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.interfaces import Step
from nmpcbench.core.simulate import ClosedLoop, controller_rng, noise_realization, simulate
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = [("cstr", "6.5min"), ("cart_spring", "16s"), ("quadrotor", "case2")]


class Hold:
    """Applies u0; no estimate."""

    needs_true_state = False

    def build(self, problem):
        self.u, self.nan = problem.plant.u0.copy(), np.full(problem.model.n, np.nan)

    def reset(self, rng):
        pass

    def step(self, k, y):
        return Step(u=self.u, x_hat=self.nan, info={})


def previous_loop(loop: ClosedLoop, seed: int) -> tuple[float, float]:
    """The loop body before buffering (F, H called as CasADi Functions): wall and step time."""
    plant, ctrl, problem = loop.plant, loop.controller, loop.problem
    t_start = time.perf_counter()
    K, n, s, m = problem.n_steps, plant.n, plant.nu, plant.ny
    W, V = noise_realization(plant, seed, K)
    ctrl.reset(controller_rng(seed))
    x = np.full((K + 1, n), np.nan)
    x_hat, y, u = np.full((K, n), np.nan), np.full((K, m), np.nan), np.full((K, s), np.nan)
    step_time = np.full(K, np.nan)
    infos = []
    x[0] = plant.x0
    F, H = loop.true_model.F, loop.model.H
    for k in range(K):
        y[k] = np.asarray(H(x[k], V[k])).ravel()
        obs = x[k].copy() if ctrl.needs_true_state else y[k].copy()
        t0 = time.perf_counter()
        st = ctrl.step(k, obs)
        step_time[k] = time.perf_counter() - t0
        uk = np.asarray(st.u, dtype=float).reshape(-1)
        if uk.size != s or not np.all(np.isfinite(uk)):
            raise RuntimeError("bad input")
        clipped = np.clip(uk, plant.u_min, plant.u_max)
        u[k] = clipped
        x_hat[k] = np.asarray(st.x_hat, dtype=float).reshape(-1)
        infos.append(st.info)
        x[k + 1] = np.asarray(F(x[k], u[k], W[k])).ravel()
        if not (np.all(np.isfinite(x[k + 1])) and np.all(x[k + 1] >= plant.x_min)
                and np.all(x[k + 1] <= plant.x_max)):
            break
    return time.perf_counter() - t_start, float(np.nansum(step_time))


def overhead(runs: int) -> list[dict]:
    rows = []
    for name, case in CASES:
        plant = create_plant(name, case)
        loop = ClosedLoop(plant, Hold())
        K = loop.problem.n_steps
        new, old = [], []
        for seed in range(runs):
            for which in (("new", "old") if seed % 2 == 0 else ("old", "new")):
                if which == "new":
                    t0 = time.perf_counter()
                    run = loop.run(seed)
                    new.append((time.perf_counter() - t0 - np.nansum(run.step_time)) / K)
                else:
                    wall, steps = previous_loop(loop, seed)
                    old.append((wall - steps) / K)
        row = {"plant": name, "case": case, "steps": K,
               "closed_loop_us_per_step": float(np.median(new) * 1e6),
               "previous_loop_us_per_step": float(np.median(old) * 1e6)}
        rows.append(row)
        print(f"{name} {case:6s} K = {K:3d}: loop overhead per step "
              f"{row['closed_loop_us_per_step']:6.1f} us (buffered)  vs "
              f"{row['previous_loop_us_per_step']:6.1f} us (plain CasADi calls)", flush=True)
    return rows


def run_vs_simulate(runs: int) -> dict:
    """A CSTR MPPI run: a built ClosedLoop's run against simulate (build + run)."""
    plant = create_plant("cstr", "6.5min")
    loop = ClosedLoop(plant, create_controller("mppi"))
    t_run, t_sim = [], []
    for seed in range(runs):
        t0 = time.perf_counter()
        loop.run(seed)
        t_run.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        simulate(plant, create_controller("mppi"), seed)
        t_sim.append(time.perf_counter() - t0)
    out = {"run_ms": float(np.median(t_run) * 1e3), "simulate_ms": float(np.median(t_sim) * 1e3)}
    print(f"cstr MPPI, one run: {out['run_ms']:.1f} ms with a built loop, "
          f"{out['simulate_ms']:.1f} ms building it too (simulate)")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    add_output_args(ap, "bench_loop.json")
    args = ap.parse_args()
    rows = overhead(args.runs)
    mppi = run_vs_simulate(max(5, args.runs // 4))
    write_results(output_path(args), {
        "benchmark": "bench_loop", "machine": platform.platform(),
        "python": platform.python_version(), "runs": args.runs, "overhead": rows,
        "cstr_mppi_run_vs_simulate": mppi})


if __name__ == "__main__":
    main()
