"""Per-step time of do-mpc's nominal MPC on its CSTR example against our NMPC on the same OCP.

    pip install do-mpc                 # or '.[bench]'; never a runtime dependency of nmpcbench
    python benchmarks/bench_dompc_speed.py [--steps 50] [--repeats 2]
        [--configs default,...] [--out PATH | --record]

do-mpc's side is its ``examples/CSTR`` (the Van de Vusse reactor of Klatt and Engell 1998, as
do-mpc ships it), its nominal MPC (``n_robust = 0``, the uncertain alpha = beta = 1): horizon
20, ``t_step = 0.005`` h, orthogonal collocation (Radau, degree 2, one element per step), the
example's scaling (T_R, T_K by 100, Q_dot by 2000, F by 100), IPOPT with output suppressed,
warm-started by do-mpc from its previous solution; cost ``(C_b - 0.6)^2`` on x_0..x_N, move
penalty ``0.1 dF^2 + 1e-3 dQ_dot^2`` on the scaled inputs; bounds C_a, C_b in [0.1, 2], T_R >=
50, T_K in [50, 140], F in [5, 100], Q_dot in [-8500, 0]; T_R <= 140 soft (slack, linear
penalty 100 per K).

Our side: ``plants/van_de_vusse.py`` with do-mpc's parameters where they differ from ours
(T0 = 130 C, VR = 10.01 l; cA0 = 5.1 is ours), ``dt = 0.005`` h, the prediction model RK4 with
2 substeps, horizon 20, the true state (do-mpc's ``StateFeedback``); the same cost in our
units (``q = (1e-4, 0)``: Q = q / band^2 = 1 on cB, none on T; ``r = 0.1 (95/100)^2, 1e-3
(8500/2000)^2``: R = r / (u_max - u_min)^2 equal to do-mpc's factor on its scaled moves), the
same bounds (the plant's constraints replaced by do-mpc's: the state bounds hard, T <= 140
soft with an L1 weight of 100 per K), F/V in [5, 100]. Our cost sums x_1..x_N (x_0 is fixed:
the same optimum). The discretizations differ (collocation against RK4 x 2), so the two plans
agree to the discretization error, not to the tolerance; the printed mean |u_ours - u_dompc|
over the run shows how close they are.

Both loops start from do-mpc's example state (0.8, 0.5, 134.14, 130) with the last input
(F, Q_dot) = (18.83, -4495.7) (our choice inside the bounds: the example leaves do-mpc's
``u0`` at zero, outside F's bounds; ours is the plant's ``u0``, do-mpc's ``u0`` the same),
are simulated by the same integrator (our RK4 with 10 substeps, no noise), and run
alternating per step in one process (the order reversed every other step), ``--repeats``
times over ``--steps`` steps. Timed: the whole ``make_step`` call (do-mpc) and
``NMPC.step`` (ours), wall (``perf_counter``) and this thread's CPU (``thread_time``); the
first step of each repeat is left out (both build lazily on the first call). Printed:
median, p95 and max per loop and the ratio of medians do-mpc / ours, wall and CPU (CPU is
the steadier one on a loaded machine). Every configuration of ``--configs`` is one more of
our loops in the rotation (``CONFIGS``); ``before`` is the default path before the screening
solve moved to qrqp and the NLP's subexpressions were shared (``solvers.shared_nlp``),
``no-cse`` the defaults without the sharing, ``ad-casadi`` the defaults with CasADi's own
choice of AD mode for the SQP's Jacobian (the default before ``jacobian = "auto"``).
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

from nmpcbench.controllers.nmpc import solvers
from nmpcbench.core.constraints import Constraint
from nmpcbench.core.simulate import controller_rng, make_problem
from nmpcbench.plugins.registry import create_controller, create_plant

DT = 0.005  # h, do-mpc's t_step
HORIZON = 20
X0 = (0.8, 0.5, 134.14, 130.0)  # do-mpc's example: C_a, C_b (mol/l), T_R, T_K (C)
U0 = (18.83, -4495.7)  # F (1/h), Q_dot (kJ/h): close to do-mpc's first move from X0
CB_REF = 0.6
#: our NMPC parameters of the same OCP (module docstring); CONFIGS adds solver settings
SAME_OCP = {
    "horizon": HORIZON, "estimator": "true", "q": (1e-4, 0.0),
    "r": (0.1 * (95 / 100) ** 2, 1e-3 * (8500 / 2000) ** 2),
    "constraints": "as_declared", "constraint_weight": 100.0, "constraint_weight_sq": 1e-4,
}
CONFIGS = {
    "default": {},
    "ipopt": {"solver": "ipopt"},
    "fatrop": {"solver": "fatrop"},
    "qrqp": {"qp_solver": "qrqp"},
    "hpipm-speed": {"solver_options": {"qpsol_options": {"hpipm": {"mode": "speed"}}}},
    "hpipm": {"qp_solver": "hpipm"},
    "compiled": {"eval_path": "compiled"},
    "qrqp-compiled": {"qp_solver": "qrqp", "eval_path": "compiled"},
    "screen-hpipm": {"screen_qp_solver": "hpipm"},  # screening on HPIPM, as the full problem
    "screen-qrqp": {"screen_qp_solver": "qrqp"},  # screening on qrqp, the full problem on HPIPM
    # the defaults before: screening on HPIPM, the NLP's subexpressions not shared (PLAIN_NLP)
    "before": {"screen_qp_solver": "hpipm"},
    "no-cse": {},  # the defaults, the NLP's subexpressions not shared
    # the defaults with CasADi's own AD mode for the SQP's Jacobian (forward here), the
    # default before jacobian = "auto" (solvers.jacobian_mode)
    "ad-casadi": {"jacobian": "casadi"},
}
#: configurations built on the NLP as the OCP gives it (solvers.shared_nlp switched off)
PLAIN_NLP = {"before", "no-cse"}


def our_plant():
    """Our Van de Vusse plant with do-mpc's example's parameters, bounds and constraints."""
    cons = (Constraint("cA", 0.1, 2.0, "hard"), Constraint("cB", 0.1, 2.0, "hard"),
            Constraint("T", 50.0, np.inf, "hard"), Constraint("TK", 50.0, 140.0, "hard"),
            Constraint("T", -np.inf, 140.0, "soft", scale=1.0))
    plant = create_plant("van_de_vusse", "setpoint", T0=130.0, VR=10.01, cB_ref=CB_REF)
    return plant.with_overrides(
        constraints=cons, dt=DT, duration=DT * 1000, x0=list(X0), x_hat0=list(X0),
        u0=list(U0), u_min=[5.0, -8500.0], u_max=[100.0, 0.0])


def build_dompc():
    """do-mpc's examples/CSTR model and nominal MPC (module docstring)."""
    with warnings.catch_warnings():  # do-mpc warns about its optional features at import
        warnings.simplefilter("ignore")
        import do_mpc
    m = do_mpc.model.Model("continuous", "SX")
    K0_ab, K0_bc, K0_ad = 1.287e12, 1.287e12, 9.043e9
    E_A_ab, E_A_bc, E_A_ad = 9758.3, 9758.3, 8560.0
    H_R_ab, H_R_bc, H_R_ad = 4.2, -11.0, -41.85
    Rou, Cp, Cp_k, A_R, V_R, m_k, T_in, K_w = 0.9342, 3.01, 2.0, 0.215, 10.01, 5.0, 130.0, 4032.0
    C_A0 = (5.7 + 4.5) / 2.0
    C_a = m.set_variable("_x", "C_a")
    C_b = m.set_variable("_x", "C_b")
    T_R = m.set_variable("_x", "T_R")
    T_K = m.set_variable("_x", "T_K")
    F = m.set_variable("_u", "F")
    Q_dot = m.set_variable("_u", "Q_dot")
    alpha = m.set_variable("_p", "alpha")
    beta = m.set_variable("_p", "beta")
    T_dif = m.set_expression("T_dif", T_R - T_K)
    K_1 = beta * K0_ab * ca.exp(-E_A_ab / (T_R + 273.15))
    K_2 = K0_bc * ca.exp(-E_A_bc / (T_R + 273.15))
    K_3 = K0_ad * ca.exp(-alpha * E_A_ad / (T_R + 273.15))
    m.set_rhs("C_a", F * (C_A0 - C_a) - K_1 * C_a - K_3 * C_a**2)
    m.set_rhs("C_b", -F * C_b + K_1 * C_a - K_2 * C_b)
    m.set_rhs("T_R", (K_1 * C_a * H_R_ab + K_2 * C_b * H_R_bc + K_3 * C_a**2 * H_R_ad)
              / (-Rou * Cp) + F * (T_in - T_R) + K_w * A_R * (-T_dif) / (Rou * Cp * V_R))
    m.set_rhs("T_K", (Q_dot + K_w * A_R * T_dif) / (m_k * Cp_k))
    m.setup()

    mpc = do_mpc.controller.MPC(m)
    s = mpc.settings
    s.n_horizon, s.n_robust, s.open_loop, s.t_step = HORIZON, 0, 0, DT
    s.state_discretization, s.collocation_type = "collocation", "radau"
    s.collocation_deg, s.collocation_ni = 2, 1
    s.store_full_solution = False
    s.supress_ipopt_output()
    mpc.scaling["_x", "T_R"] = 100
    mpc.scaling["_x", "T_K"] = 100
    mpc.scaling["_u", "Q_dot"] = 2000
    mpc.scaling["_u", "F"] = 100
    track = (m.x["C_b"] - CB_REF) ** 2
    mpc.set_objective(mterm=track, lterm=track)
    mpc.set_rterm(F=0.1, Q_dot=1e-3)
    for name, lo, hi in (("C_a", 0.1, 2.0), ("C_b", 0.1, 2.0), ("T_R", 50.0, None),
                         ("T_K", 50.0, 140.0)):
        mpc.bounds["lower", "_x", name] = lo
        if hi is not None:
            mpc.bounds["upper", "_x", name] = hi
    mpc.bounds["lower", "_u", "F"], mpc.bounds["upper", "_u", "F"] = 5.0, 100.0
    mpc.bounds["lower", "_u", "Q_dot"], mpc.bounds["upper", "_u", "Q_dot"] = -8500.0, 0.0
    mpc.set_nl_cons("T_R", m.x["T_R"], ub=140, soft_constraint=True, penalty_term_cons=1e2)
    mpc.set_uncertainty_values(alpha=np.array([1.0]), beta=np.array([1.0]))
    mpc.setup()
    mpc.x0 = np.array(X0).reshape(-1, 1)
    mpc.u0 = np.array(U0).reshape(-1, 1)
    mpc.set_initial_guess()
    return mpc


def run(steps: int, repeats: int, configs: list[str]) -> dict:
    plant = our_plant()
    problem = make_problem(plant, duration=DT * steps,
                           model=plant.discretize(DT, "rk4", 2))
    sim = plant.discretize(DT, "rk4", 10).F
    w0 = ca.DM.zeros(plant.nw)
    names = ["do-mpc", *configs]
    times = {n: [] for n in names}
    cpu = {n: [] for n in names}
    u_traj = {n: [] for n in names}
    x_final = {}
    for rep in range(repeats):
        loops = {"do-mpc": build_dompc()}
        for c in configs:
            ctrl = create_controller("nmpc", {**SAME_OCP, **CONFIGS[c]})
            shared = solvers.shared_nlp
            if c in PLAIN_NLP:
                solvers.shared_nlp = lambda nlp: nlp
            try:
                ctrl.build(problem)
            finally:
                solvers.shared_nlp = shared
            ctrl.reset(controller_rng(rep))
            loops[c] = ctrl
        x = {n: np.array(X0) for n in names}
        for k in range(steps):
            order = names if k % 2 == 0 else names[::-1]
            for n in order:
                t0, c0 = time.perf_counter(), time.thread_time()
                if n == "do-mpc":
                    u = np.asarray(loops[n].make_step(x[n].reshape(-1, 1))).ravel()
                else:
                    u = loops[n].step(k, x[n]).u
                dc, dt = time.thread_time() - c0, time.perf_counter() - t0
                if k > 0:
                    times[n].append(dt)
                    cpu[n].append(dc)
                if rep == 0:
                    u_traj[n].append(u.copy())
                x[n] = np.asarray(sim(x[n], np.clip(u, plant.u_min, plant.u_max), w0)).ravel()
        x_final = {n: x[n].tolist() for n in names}
    out = {"steps": steps, "repeats": repeats, "loops": {}}
    ref_u = np.array(u_traj["do-mpc"])
    ref_med = float(np.median(times["do-mpc"]))
    ref_cpu = float(np.median(cpu["do-mpc"]))
    u_range = plant.u_max - plant.u_min
    print(f"do-mpc CSTR example, nominal, horizon {HORIZON}, {steps} steps x {repeats}, "
          "alternating per step; per-step time (ms):")
    for n in names:
        t, c = np.array(times[n]) * 1e3, np.array(cpu[n]) * 1e3
        du = np.mean(np.abs(np.array(u_traj[n]) - ref_u) / u_range, axis=0)
        row = {"wall_ms_median": float(np.median(t)), "wall_ms_p95": float(np.percentile(t, 95)),
               "wall_ms_max": float(t.max()), "cpu_ms_median": float(np.median(c)),
               "cpu_ms_p95": float(np.percentile(c, 95)),
               "mean_abs_du_over_range_vs_dompc": du.tolist(), "x_final": x_final[n]}
        row["ratio_wall"] = ref_med * 1e3 / row["wall_ms_median"]
        row["ratio_cpu"] = ref_cpu * 1e3 / row["cpu_ms_median"]
        out["loops"][n] = row
        print(f"  {n:10s} wall median {row['wall_ms_median']:8.3f} p95 {row['wall_ms_p95']:8.3f} "
              f"max {row['wall_ms_max']:8.2f}  do-mpc/this {row['ratio_wall']:6.1f}x   CPU "
              f"median {row['cpu_ms_median']:8.3f} p95 {row['cpu_ms_p95']:8.3f}  do-mpc/this "
              f"{row['ratio_cpu']:6.1f}x   mean|du|/range vs do-mpc "
              f"{np.round(du, 5).tolist()}  x_N {np.round(x_final[n], 4).tolist()}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--configs", default="default,qrqp,compiled,qrqp-compiled,ipopt")
    add_output_args(ap, "bench_dompc_speed.json")
    args = ap.parse_args(argv)
    configs = args.configs.split(",")
    bad = [c for c in configs if c not in CONFIGS]
    if bad or args.steps < 2 or args.repeats < 1:
        print(f"bench_dompc_speed: unknown configs {bad} (use {list(CONFIGS)}), or --steps < 2 "
              "or --repeats < 1", file=sys.stderr)
        return 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import do_mpc
    result = {"machine": platform.platform(), "python": sys.version.split()[0],
              "casadi": ca.__version__, "do_mpc": do_mpc.__version__,
              "configs": {c: {**SAME_OCP, **CONFIGS[c]} for c in configs},
              **run(args.steps, args.repeats, configs),
              "command": "python benchmarks/bench_dompc_speed.py " + " ".join(
                  argv if argv is not None else sys.argv[1:])}
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
