"""do-mpc's MPC + EKF against our default NMPC + EKF on the same discrete CSTR, side by side.

    pip install -e '.[bench]'          # do-mpc (never a runtime dependency of nmpcbench)
    python benchmarks/bench_dompc.py [--seeds 5] [--case 6.5min] [--alternate run|step|both]
        [--out PATH | --record]

What each side runs, on the CSTR of ``plants/cstr.py`` (the 6.5 min case by default):

- **the same model**: our ``DiscreteModel.F(x, u, 0)`` (explicit Euler at dt = 0.05 min) is
  written into a do-mpc ``Model("discrete")`` as the right-hand side of x (its CasADi SX
  expression), with an additive process noise variable on it and the measurement y = T with
  measurement noise; the true plant of both loops is our ``F`` with the same noise
  realization (``noise_realization(plant, seed)``: common random numbers).
- **the same OCP**: horizon 10 steps; stage cost ``Q (C_ref - C)^2`` on the predicted states
  and ``R (u_i - u_{i-1})^2`` on the input moves (u_{-1} = the last applied input), with our
  physical weights ``Q = q / e^2``, ``R = r / du^2`` (``NMPC.describe``); the same exterior
  quadratic penalty on the scaled state box; input bounds [80, 120] l/min pulled inside by our
  ``bound_margin``. do-mpc sums the tracking cost over x_0..x_N (lterm on x_0..x_{N-1}, mterm
  on x_N), ours over x_1..x_N: x_0 is fixed, so the optimum is the same. do-mpc scales states
  and inputs by the same factors as ours (its rate penalty acts on scaled inputs, so its
  factor is ``R u_scale^2``). do-mpc solves with IPOPT (MUMPS), warm-started by do-mpc from
  its previous solution, output suppressed; everything else is do-mpc's default.
- **the estimators**: do-mpc's ``estimator.EKF`` (``make_step(y, u_prev, Q, R)``: predict
  with the previous input, then update; A and C from do-mpc's linearization) with our
  discrete process-noise covariance ``G Sw G' dt`` and measurement covariance; ours is
  ``controllers/estimators/ekf.py`` (filterpy's update form, one compiled call on the CasADi
  Jacobians). Both start from the plant's
  ``x_hat0``, ``P0``. One difference: at step 0 do-mpc's EKF predicts over one step with u0
  before its first update, ours updates x_hat0 directly.
- **ours**: ``create_controller("nmpc", {"estimator": "ekf", "constraints": "none"})``, the
  default solver, without the plant's declared constraints (do-mpc's OCP has none); for
  reference, the same with ``solver = "ipopt"``, and the default with the constraints as a
  study uses them (``"constraints": "soft"``: exact L1 slacks, two per stage on the CSTR).

The four loops run in one process, interleaved: ``run`` (one whole run each in turn, the
order rotating with the seed) and ``step`` (one step each in turn, the order rotating every
step); both by default. They share the machine's load either way; the time of a step is the
wall time of the whole controller call (estimator + MPC). Per-step alternation makes every
step start with caches that the other tools' steps have evicted, which costs the faster loop
more (a controller in a real loop runs alone, as in ``run``). Printed: per-step medians and
95th percentiles, the ratio do-mpc / ours (medians), and the final true and estimated states
of every loop. Absolute times depend on the machine and its load; the ratio is side by side.
Both the wall time (``time.perf_counter``) and the thread's CPU time (``time.thread_time``:
not counting time the thread waited for a core other processes held) are recorded; on a
loaded machine the CPU-time ratio is the steadier one.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
import warnings

import casadi as ca
import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.simulate import controller_rng, make_problem, noise_realization
from nmpcbench.plugins.registry import create_controller, create_plant


def build_dompc(problem, nmpc):
    """do-mpc MPC and EKF for ``problem`` with the weights, bounds and horizon of ``nmpc``
    (a reset NMPC), see the module docstring."""
    with warnings.catch_warnings():  # do-mpc warns about its optional features at import
        warnings.simplefilter("ignore")
        import do_mpc
    plant, model = problem.plant, problem.model
    ocp = nmpc.ocp
    m = do_mpc.model.Model("discrete", "SX")
    x = m.set_variable("_x", "x", (model.n, 1))
    u = m.set_variable("_u", "u", (model.nu, 1))
    m.set_rhs("x", model.F(x, u, ca.DM.zeros(model.nw)), process_noise=True)
    m.set_meas("y", plant.h(x), meas_noise=True)
    m.setup()

    idx = list(problem.controlled)
    x_off, x_sc = (plant.x_max + plant.x_min) / 2, (plant.x_max - plant.x_min) / 2
    ref = ca.DM(problem.reference_window(0, 1)[0])
    xt = (x - ca.DM(x_off)) / ca.DM(x_sc)
    box = nmpc.config.box_weight * (ca.sumsqr(ca.fmax(0, xt - 1)) + ca.sumsqr(ca.fmax(0, -1 - xt)))
    track = ca.sumsqr(ca.DM(np.sqrt(ocp.Q)) * (ref - x[idx])) + box
    mpc = do_mpc.controller.MPC(m)
    mpc.settings.n_horizon = ocp.N
    mpc.settings.t_step = model.dt
    mpc.settings.n_robust = 0
    mpc.settings.store_full_solution = False
    mpc.settings.supress_ipopt_output()
    mpc.set_objective(lterm=track, mterm=track)
    mpc.set_rterm(u=ocp.R * ocp.u_scale**2)  # do-mpc penalizes moves of the scaled input
    margin = nmpc.config.bound_margin * (plant.u_max - plant.u_min)
    mpc.bounds["lower", "_u", "u"] = plant.u_min + margin
    mpc.bounds["upper", "_u", "u"] = plant.u_max - margin
    mpc.scaling["_x", "x"] = x_sc
    mpc.scaling["_u", "u"] = ocp.u_scale
    mpc.setup()
    mpc.x0 = plant.x_hat0.reshape(-1, 1)
    mpc.u0 = plant.u0.reshape(-1, 1)
    mpc.set_initial_guess()

    ekf = do_mpc.estimator.EKF(m)
    ekf.settings.t_step = model.dt
    ekf.setup()
    ekf.x0 = plant.x_hat0.reshape(-1, 1)
    ekf.P0 = np.diag(plant.P0) if np.ndim(plant.P0) == 1 else np.asarray(plant.P0)
    ekf.set_initial_guess()
    return mpc, ekf


class DompcLoop:
    """do-mpc's EKF then MPC per step."""

    def __init__(self, problem, nmpc) -> None:
        self.mpc, self.ekf = build_dompc(problem, nmpc)
        self.Qk = np.asarray(problem.model.Q)
        self.Rk = np.asarray(problem.model.R)
        self.u_prev = problem.plant.u0.reshape(-1, 1).copy()

    def step(self, k: int, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x_hat = self.ekf.make_step(y.reshape(-1, 1), self.u_prev, self.Qk, self.Rk)
        u = self.mpc.make_step(x_hat)
        self.u_prev = u
        return u.ravel(), x_hat.ravel()


class OursLoop:
    """Our NMPC (estimator included) through the Controller protocol."""

    def __init__(self, ctrl) -> None:
        self.ctrl = ctrl

    def step(self, k: int, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st = self.ctrl.step(k, y)
        return st.u, st.x_hat


#: our NMPC as do-mpc's OCP has it: the plant's declared constraints (T <= 470 K hard, 460 K
#: soft) left out, as do-mpc gets none; the loop "ours (default, constraints)" adds them (two
#: slacks per stage, the default of a study) to show what they cost.
SAME_OCP = {"estimator": "ekf", "constraints": "none"}


def run_seed(case: str, seed: int, alternate: str) -> dict[str, dict]:
    """The four loops of the module docstring on ``seed``, alternating per step or per run
    (the order rotates with the step or the seed)."""
    plant = create_plant("cstr", case)
    problem = make_problem(plant)
    model = problem.model
    built = {}
    for name, extra in (("ours (default)", {}), ("ours (ipopt)", {"solver": "ipopt"}),
                        ("ours (default, constraints)", {"constraints": "soft"})):
        ctrl = create_controller("nmpc", {**SAME_OCP, **extra})
        ctrl.build(problem)
        ctrl.reset(controller_rng(seed))
        built[name] = ctrl
    loops = {"do-mpc": DompcLoop(problem, built["ours (default)"]),
             **{name: OursLoop(ctrl) for name, ctrl in built.items()}}
    K = problem.n_steps
    W, V = noise_realization(plant, seed, K)
    state = {name: {"x": plant.x0.copy(), "t": [], "cpu": [], "x_hat": None} for name in loops}
    names = list(loops)

    def advance(name: str, k: int) -> None:
        s = state[name]
        y = np.asarray(model.H(s["x"], V[k])).ravel()
        t0, c0 = time.perf_counter(), time.thread_time()
        u, x_hat = loops[name].step(k, y)
        s["cpu"].append(time.thread_time() - c0)
        s["t"].append(time.perf_counter() - t0)
        u = np.clip(np.asarray(u, dtype=float).ravel(), plant.u_min, plant.u_max)
        s["x"] = np.asarray(model.F(s["x"], u, W[k])).ravel()
        s["x_hat"], s["u"] = x_hat, u

    def rotated(i: int) -> list[str]:
        return names[i % len(names):] + names[: i % len(names)]

    if alternate == "step":
        for k in range(K):
            for name in rotated(k):
                advance(name, k)
    else:
        for name in rotated(seed):
            for k in range(K):
                advance(name, k)
    return {name: {"step_s": s["t"][1:], "cpu_s": s["cpu"][1:], "x_final": s["x"].tolist(),
                   "x_hat_final": np.asarray(s["x_hat"]).tolist(), "u_final": s["u"].tolist()}
            for name, s in state.items()}


def measure(case: str, seeds: int, alternate: str) -> dict:
    per_seed = [run_seed(case, seed, alternate) for seed in range(seeds)]
    names = list(per_seed[0])
    times = {n: np.concatenate([r[n]["step_s"] for r in per_seed]) * 1e3 for n in names}
    cpu = {n: np.concatenate([r[n]["cpu_s"] for r in per_seed]) * 1e3 for n in names}
    med = {n: float(np.median(t)) for n, t in times.items()}
    p95 = {n: float(np.percentile(t, 95)) for n, t in times.items()}
    cpu_med = {n: float(np.median(t)) for n, t in cpu.items()}
    print(f"\nCSTR {case}, {seeds} seeds, horizon 10; per-step time of estimator + MPC (ms), "
          f"steps 1..K of every run, loops interleaved per {alternate}:")
    for n in names:
        print(f"  {n:16s} wall median {med[n]:7.3f}  p95 {p95[n]:7.3f}  do-mpc / this "
              f"{med['do-mpc'] / med[n]:6.1f}x   CPU median {cpu_med[n]:7.3f}  do-mpc / this "
              f"{cpu_med['do-mpc'] / cpu_med[n]:6.1f}x")
    print("final states (seed, loop: true x, estimate x_hat, last u):")
    for seed, r in enumerate(per_seed):
        for n in names:
            print(f"  {seed} {n:16s} x = {np.round(r[n]['x_final'], 6).tolist()}  x_hat = "
                  f"{np.round(r[n]['x_hat_final'], 6).tolist()}  u = "
                  f"{np.round(r[n]['u_final'], 4).tolist()}", flush=True)
    return {"median_ms": med, "p95_ms": p95, "cpu_median_ms": cpu_med,
            "ratio_dompc_over": {n: med["do-mpc"] / med[n] for n in names},
            "cpu_ratio_dompc_over": {n: cpu_med["do-mpc"] / cpu_med[n] for n in names},
            "final": [{n: {k: v for k, v in r[n].items() if k not in ("step_s", "cpu_s")}
                       for n in names}
                      for r in per_seed]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--case", default="6.5min")
    ap.add_argument("--alternate", choices=["run", "step", "both"], default="both",
                    help="interleave the loops per run, per step, or measure both (default)")
    add_output_args(ap, "bench_dompc.json")
    args = ap.parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import do_mpc
    ours = create_controller("nmpc").config
    modes = ["run", "step"] if args.alternate == "both" else [args.alternate]
    result = {
        "machine": platform.platform(), "python": sys.version.split()[0],
        "casadi": ca.__version__, "do_mpc": do_mpc.__version__, "case": args.case,
        "seeds": args.seeds, "our_default": {"solver": ours.solver, "qp_solver": ours.qp_solver},
        "alternate": {mode: measure(args.case, args.seeds, mode) for mode in modes},
        "command": "python benchmarks/bench_dompc.py " + " ".join(
            argv if argv is not None else sys.argv[1:]),
    }
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
