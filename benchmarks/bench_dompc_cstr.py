"""do-mpc's own examples/CSTR (nominal and robust MPC) beside the loops of studies/dompc_cstr.toml.

    pip install -e '.[bench]'          # do-mpc (never a runtime dependency of nmpcbench)
    python benchmarks/bench_dompc_cstr.py [--plant mismatch|nominal|both] [--steps 50]
        [--substeps N] [--our-model study|collocation] [--out PATH | --record]

do-mpc's side is its example as shipped (``examples/CSTR`` of do-mpc 5.1.x:
``template_model.py``, ``template_mpc.py``, ``template_simulator.py``, ``main.py``), rebuilt
below statement by statement: the continuous model with the uncertain parameters alpha and
beta, an MPC with horizon 20, t_step 0.005 h, Radau collocation of degree 2 (one element),
do-mpc's scaling, objective, rterm, bounds and the soft T_R <= 140 C (penalty 1e2), IPOPT
output suppressed; the robust MPC with ``n_robust = 1`` and alpha in {1, 1.05, 0.95}, beta in
{1, 1.1, 0.9}, the nominal one with the nominal values only (``n_robust = 0``); the simulator
is CVODES at 1e-10 with the plant's alpha and beta (``--plant mismatch``: 0.95 and 1.1, do-mpc's
robustness case; ``nominal``: 1 and 1, as its ``template_simulator.py`` ships); state feedback;
x0 = (0.8, 0.5, 134.14, 130) and do-mpc's initial u_prev = 0.

``--dompc-model rk4`` gives do-mpc's MPC our prediction model instead (a discrete do-mpc model:
RK4 of its right-hand side with our substeps), so that the two loops differ by the
formulation (do-mpc constrains T_R on x_0..x_{N-1}, we on x_1..x_N; our slack's small
quadratic term; the input bounds' margin) and the solvers only; ``both`` (default) runs
either.

``--our-model collocation`` (written to ``bench_dompc_cstr_collocation.json``) gives our
controllers do-mpc's prediction model instead of the study's RK4: our collocation model
(:mod:`nmpcbench.core.collocation`) of do-mpc's scheme, Radau of degree 2 with one element
per step (``--substeps`` elements if given). With do-mpc's
own collocation the two sides then predict with the same collocation equations (do-mpc solves
them as NLP constraints, we by the model's fixed Newton iterations).

``--dompc-tol 1e-12`` solves do-mpc's NLP to that IPOPT tolerance (``_tight`` in the file
name). do-mpc's optimum is flat in the jacket heat Q_K and at its default IPOPT settings the
robust MPC stops 24 W (of 109) short of it at the first step (measured: its first input
-108.9 W, at 1e-12 -85.0 W, ours -84.2 W); that, not the formulation, was most of the
multi-stage gap: with the same collocation model on both sides it falls from 0.34 K to
0.018 K in T (nominal plant) and from 0.10 K to 0.004 K (mismatch)
(``results/bench_dompc_cstr_collocation*.json``).

Our side: the two controllers of ``studies/dompc_cstr.toml`` (their parameters and prediction
model read from the file; ``--substeps`` changes the RK4 substeps), on the plant case
``van_de_vusse/dompc``, the true plant RK4 with the case's substeps and the same alpha, beta.

The loops alternate step by step in one process (do-mpc's step, then ours, the order swapping
every step), so they share the machine's load. Printed and written: per controller and plant
the largest differences of the trajectories (states at k = 0..K, inputs), the largest T_R and
the samples above 140 C on each side, and the CPU time per step (``time.thread_time``: not
counting time the thread waited for a core; wall time too), medians, p95 and the ratio do-mpc
/ ours. Absolute times depend on the machine and its load; the ratio is side by side.
"""

from __future__ import annotations

import argparse
import itertools
import platform
import sys
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
from _results import add_output_args, output_path, write_results

from nmpcbench.core.simulate import controller_rng, make_problem
from nmpcbench.plugins.registry import create_controller, create_plant
from nmpcbench.study.load import load_study

STUDY = Path(__file__).resolve().parents[1] / "studies" / "dompc_cstr.toml"
X0 = np.array([0.8, 0.5, 134.14, 130.0])
PLANTS = {"mismatch": (0.95, 1.1), "nominal": (1.0, 1.0)}


def _do_mpc():
    with warnings.catch_warnings():  # do-mpc warns about its optional features at import
        warnings.simplefilter("ignore")
        import do_mpc
    return do_mpc


def dompc_model(rk4_substeps: int | None = None):
    """do-mpc's template_model.py; with ``rk4_substeps``, the same right-hand side as a
    discrete model, ``rk4_substeps`` RK4 steps over t_step (our prediction model's scheme)."""
    m = _do_mpc().model.Model("continuous" if rk4_substeps is None else "discrete", "SX")
    K0_ab, K0_bc, K0_ad = 1.287e12, 1.287e12, 9.043e9
    E_A_ab, E_A_bc, E_A_ad = 9758.3, 9758.3, 8560.0
    H_R_ab, H_R_bc, H_R_ad = 4.2, -11.0, -41.85
    Rou, Cp, Cp_k, A_R, V_R, m_k = 0.9342, 3.01, 2.0, 0.215, 10.01, 5.0
    T_in, K_w, C_A0 = 130.0, 4032.0, (5.7 + 4.5) / 2.0
    C_a, C_b = m.set_variable("_x", "C_a"), m.set_variable("_x", "C_b")
    T_R, T_K = m.set_variable("_x", "T_R"), m.set_variable("_x", "T_K")
    F, Q_dot = m.set_variable("_u", "F"), m.set_variable("_u", "Q_dot")
    alpha, beta = m.set_variable("_p", "alpha"), m.set_variable("_p", "beta")
    T_dif = m.set_expression("T_dif", T_R - T_K)
    K_1 = beta * K0_ab * ca.exp(-E_A_ab / (T_R + 273.15))
    K_2 = K0_bc * ca.exp(-E_A_bc / (T_R + 273.15))
    K_3 = K0_ad * ca.exp(-alpha * E_A_ad / (T_R + 273.15))
    rhs = ca.vertcat(
        F * (C_A0 - C_a) - K_1 * C_a - K_3 * C_a**2,
        -F * C_b + K_1 * C_a - K_2 * C_b,
        (K_1 * C_a * H_R_ab + K_2 * C_b * H_R_bc + K_3 * C_a**2 * H_R_ad) / (-Rou * Cp)
        + F * (T_in - T_R) + K_w * A_R * (-T_dif) / (Rou * Cp * V_R),
        (Q_dot + K_w * A_R * T_dif) / (m_k * Cp_k))
    if rk4_substeps is not None:  # x_next of RK4 (plants/../core/model.py: integrate)
        x = ca.vertcat(C_a, C_b, T_R, T_K)
        f = ca.Function("f", [x, ca.vertcat(F, Q_dot, alpha, beta)], [rhs])
        p, h, xk = ca.vertcat(F, Q_dot, alpha, beta), 0.005 / rk4_substeps, x
        for _ in range(rk4_substeps):
            k1 = f(xk, p)
            k2 = f(xk + h / 2 * k1, p)
            k3 = f(xk + h / 2 * k2, p)
            k4 = f(xk + h * k3, p)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        rhs = xk
    for i, name in enumerate(("C_a", "C_b", "T_R", "T_K")):
        m.set_rhs(name, rhs[i])
    m.setup()
    return m


def dompc_mpc(m, robust: bool, tol: float | None = None):
    """do-mpc's template_mpc.py (``robust = False``: the nominal values only, n_robust 0);
    ``tol``: IPOPT's tolerance instead of do-mpc's defaults (also as the acceptable one)."""
    c = _do_mpc().controller.MPC(m)
    if tol is not None:
        c.settings.nlpsol_opts.update({"ipopt.tol": tol, "ipopt.acceptable_tol": tol,
                                       "ipopt.max_iter": 3000})
    c.settings.n_horizon = 20
    c.settings.n_robust = 1 if robust else 0
    c.settings.open_loop = 0
    c.settings.t_step = 0.005
    c.settings.state_discretization = "collocation"
    c.settings.collocation_type = "radau"
    c.settings.collocation_deg = 2
    c.settings.collocation_ni = 1
    c.settings.store_full_solution = True
    c.settings.supress_ipopt_output()
    c.scaling["_x", "T_R"] = 100
    c.scaling["_x", "T_K"] = 100
    c.scaling["_u", "Q_dot"] = 2000
    c.scaling["_u", "F"] = 100
    c.set_objective(mterm=(m.x["C_b"] - 0.6) ** 2, lterm=(m.x["C_b"] - 0.6) ** 2)
    c.set_rterm(F=0.1, Q_dot=1e-3)
    for name, lo in (("C_a", 0.1), ("C_b", 0.1), ("T_R", 50), ("T_K", 50)):
        c.bounds["lower", "_x", name] = lo
    for name, hi in (("C_a", 2), ("C_b", 2), ("T_K", 140)):
        c.bounds["upper", "_x", name] = hi
    c.bounds["lower", "_u", "F"], c.bounds["upper", "_u", "F"] = 5, 100
    c.bounds["lower", "_u", "Q_dot"], c.bounds["upper", "_u", "Q_dot"] = -8500, 0.0
    c.set_nl_cons("T_R", m.x["T_R"], ub=140, soft_constraint=True, penalty_term_cons=1e2)
    if robust:
        c.set_uncertainty_values(alpha=np.array([1.0, 1.05, 0.95]),
                                 beta=np.array([1.0, 1.1, 0.9]))
    else:
        c.set_uncertainty_values(alpha=np.array([1.0]), beta=np.array([1.0]))
    c.setup()
    return c


def dompc_simulator(m, alpha: float, beta: float):
    """do-mpc's template_simulator.py with the plant's alpha and beta."""
    s = _do_mpc().simulator.Simulator(m)
    s.set_param(integration_tool="cvodes", abstol=1e-10, reltol=1e-10, t_step=0.005)
    p = s.get_p_template()
    p["alpha"], p["beta"] = alpha, beta
    s.set_p_fun(lambda t: p)
    s.setup()
    return s


class DoMpcLoop:
    """do-mpc's main.py loop, one step per call."""

    def __init__(self, robust: bool, alpha: float, beta: float,
                 rk4_substeps: int | None = None, tol: float | None = None) -> None:
        m = dompc_model(rk4_substeps)
        self.mpc = dompc_mpc(m, robust, tol)
        self.sim = dompc_simulator(dompc_model(), alpha, beta)  # CVODES either way
        self.x = X0.reshape(-1, 1)
        self.mpc.x0 = self.sim.x0 = self.x
        self.mpc.set_initial_guess()
        self.sim.set_initial_guess()

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        u = self.mpc.make_step(self.x)
        self.x = self.sim.make_step(u)
        return np.asarray(u).ravel(), np.asarray(self.x).ravel()


class OurLoop:
    """The study's controller on van_de_vusse/dompc against the true plant (alpha, beta)."""

    def __init__(self, params: dict, model: dict, alpha: float, beta: float,
                 substeps: int | None) -> None:
        plant = create_plant("van_de_vusse", "dompc")
        true = create_plant("van_de_vusse", "dompc", alpha=alpha, beta=beta)
        sub = int(model.get("substeps", 1)) if substeps is None else substeps
        options = {k: v for k, v in model.items() if k not in ("method", "substeps")}
        self.problem = make_problem(plant, model=plant.discretize(
            None, model.get("method", "euler"), sub, **options))
        self.truth = true.discretize(plant.dt, plant.true_method, plant.true_substeps)
        self.ctrl = create_controller("nmpc", params)
        self.ctrl.build(self.problem)
        self.ctrl.reset(controller_rng(0))
        self.plant, self.x, self.k = plant, plant.x0.copy(), 0

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        st = self.ctrl.step(self.k, self.x.copy())
        u = np.clip(np.asarray(st.u, float), self.plant.u_min, self.plant.u_max)
        self.x = self.truth.step(self.x, u)
        self.k += 1
        return u, self.x


def compare(label: str, params: dict, model: dict, robust: bool, plant: str, steps: int,
            substeps: int | None, dompc_model: str = "collocation",
            dompc_tol: float | None = None) -> dict:
    """One pair of loops, alternating step by step (module docstring)."""
    alpha, beta = PLANTS[plant]
    sub = int(model.get("substeps", 1)) if substeps is None else substeps
    t0 = time.perf_counter()
    theirs = DoMpcLoop(robust, alpha, beta, None if dompc_model == "collocation" else sub,
                       dompc_tol)
    build_dompc = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours = OurLoop(params, model, alpha, beta, substeps)
    build_ours = time.perf_counter() - t0
    X = {"do-mpc": [X0.copy()], "ours": [X0.copy()]}
    U = {"do-mpc": [], "ours": []}
    cpu = {"do-mpc": [], "ours": []}
    wall = {"do-mpc": [], "ours": []}
    for k in range(steps):
        order = (("do-mpc", theirs), ("ours", ours))
        for name, loop in order if k % 2 == 0 else order[::-1]:
            c0, w0 = time.thread_time(), time.perf_counter()
            u, x = loop.step()
            cpu[name].append(time.thread_time() - c0)  # controller and plant step
            wall[name].append(time.perf_counter() - w0)
            X[name].append(x.copy())
            U[name].append(u.copy())
    Xd, Xo = np.array(X["do-mpc"]), np.array(X["ours"])
    Ud, Uo = np.array(U["do-mpc"]), np.array(U["ours"])
    dx, du = np.abs(Xd - Xo).max(axis=0), np.abs(Ud - Uo).max(axis=0)
    ms = {k: 1e3 * np.asarray(v) for k, v in cpu.items()}
    out = {
        "controller": label, "robust": robust, "plant": plant, "alpha": alpha, "beta": beta,
        "steps": steps, "dompc_model": dompc_model, "our_substeps": sub,
        "dompc_ipopt_tol": dompc_tol,
        "max_abs_diff": {"cA": dx[0], "cB": dx[1], "T": dx[2], "TK": dx[3], "F/V": du[0],
                         "Q_K": du[1]},
        "T_max": {"do-mpc": float(Xd[:, 2].max()), "ours": float(Xo[:, 2].max())},
        "steps_above_140": {"do-mpc": int((Xd[:, 2] > 140).sum()),
                            "ours": int((Xo[:, 2] > 140).sum())},
        "cB_final": {"do-mpc": float(Xd[-1, 1]), "ours": float(Xo[-1, 1])},
        "cpu_ms": {k: {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}
                   for k, v in ms.items()},
        "wall_ms_median": {k: 1e3 * float(np.median(v)) for k, v in wall.items()},
        "cpu_ratio_dompc_over_ours": float(np.median(ms["do-mpc"]) / np.median(ms["ours"])),
        "build_s": {"do-mpc": build_dompc, "ours": build_ours},
        "trajectories": {"x_dompc": Xd.tolist(), "x_ours": Xo.tolist(), "u_dompc": Ud.tolist(),
                         "u_ours": Uo.tolist()},
    }
    out["max_abs_diff"] = {k: float(v) for k, v in out["max_abs_diff"].items()}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", choices=["mismatch", "nominal", "both"], default="both")
    ap.add_argument("--steps", type=int, default=50, help="closed-loop steps (do-mpc's 50)")
    ap.add_argument("--substeps", type=int, default=None,
                    help="RK4 substeps of our prediction model (default: the study's)")
    ap.add_argument("--our-model", choices=["study", "collocation"], default="study",
                    help="our prediction model: the study's (RK4), or our collocation model "
                         "of do-mpc's scheme (Radau, degree 2)")
    ap.add_argument("--dompc-model", choices=["collocation", "rk4", "both"], default="both",
                    help="do-mpc's prediction model: its example's Radau collocation, or our "
                         "RK4 (the same discrete model on both sides: then the loops differ "
                         "by the formulation and the solvers only)")
    ap.add_argument("--dompc-tol", type=float, default=None,
                    help="IPOPT tolerance of do-mpc's MPC (default: do-mpc's settings); its "
                         "optimum is flat in Q_K, and at its defaults IPOPT stops 20-70 W "
                         "short of it in the multi-stage problem")
    add_output_args(ap, "bench_dompc_cstr.json")
    args = ap.parse_args(argv)
    if args.our_model == "collocation":  # its own committed file beside the RK4 one
        args.output_name = "bench_dompc_cstr_collocation.json"
    if args.dompc_tol is not None:
        args.output_name = args.output_name.replace(".json", "_tight.json")
    study = load_study(STUDY, build=False)
    plants = ["mismatch", "nominal"] if args.plant == "both" else [args.plant]
    kinds = ["collocation", "rk4"] if args.dompc_model == "both" else [args.dompc_model]
    rows = []
    for plant, spec, kind in itertools.product(plants, study.controllers, kinds):
        robust = "robust" in spec.params
        model = dict(spec.model) if args.our_model == "study" else {
            "method": "collocation", "substeps": 1, "degree": 2, "scheme": "radau"}
        r = compare(spec.label, dict(spec.params), model, robust, plant,
                    args.steps, args.substeps, kind, args.dompc_tol)
        r["our_model"] = {**model, **({} if args.substeps is None else
                                      {"substeps": args.substeps})}
        rows.append(r)
        d, c = r["max_abs_diff"], r["cpu_ms"]
        print(f"{spec.label:<17} plant {plant:<8} ours {model['method']:<11} do-mpc {kind:<11} "
              f"max|dcB| {d['cB']:.2e} mol/l  "
              f"max|dT| {d['T']:.3f} K  T_max do-mpc {r['T_max']['do-mpc']:.2f} ours "
              f"{r['T_max']['ours']:.2f} C  >140: {r['steps_above_140']['do-mpc']} / "
              f"{r['steps_above_140']['ours']}  CPU/step ms do-mpc "
              f"{c['do-mpc']['median']:.1f} ours {c['ours']['median']:.1f} (ratio "
              f"{r['cpu_ratio_dompc_over_ours']:.2f})", flush=True)
    result = {
        "machine": platform.platform(), "python": sys.version.split()[0],
        "do_mpc": _do_mpc().__version__, "casadi": ca.__version__,
        "study": str(STUDY.name), "substeps": args.substeps, "our_model": args.our_model,
        "dompc_ipopt_tol": args.dompc_tol,
        "rows": rows,
        "note": "CPU times on a shared, loaded machine; compare the ratios (side by side)",
    }
    write_results(output_path(args), result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
