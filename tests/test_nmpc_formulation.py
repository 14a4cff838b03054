"""NMPC formulation options: the variable scaling does not change the OCP's solution, and the
Gauss-Newton Hessian converges where the exact Hessian's SQP does not.

Measured (seed 10000, held out): CSTR 6.5 min closed loop, scaled and physical variables, the
applied inputs differ by at most 1.4e-7 l/min (the solver tolerance), asserted 1e-4. On the
bioreactor's unstable case the exact-Hessian SQP runs into its 30-iteration limit in 3 of 200
steps; from the same warm start the Gauss-Newton SQP converges in 3-4 iterations, to IPOPT's
optimum (asserted: <= 10 iterations, plans within 1e-5 of the scaled range).
"""

import numpy as np
import pytest

from nmpcbench.controllers.nmpc import chain
from nmpcbench.controllers.nmpc.ocp import gauss_newton_hessian
from nmpcbench.controllers.nmpc.solvers import make_solver
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant


def test_scaled_and_physical_variables_give_the_same_closed_loop(cstr):
    u = {}
    for scaling in ("box", "none"):
        ctrl = create_controller("nmpc", {"solver": "sqp", "scaling": scaling})
        run = ClosedLoop(cstr, ctrl).run(10000)
        assert not any(i["fallback"] for i in run.info)
        u[scaling] = run.u
    assert np.max(np.abs(u["box"] - u["none"])) < 1e-4 * float(np.max(cstr.u_max - cstr.u_min))


def test_gauss_newton_hessian_is_the_cost_hessian_where_the_model_is_linear(cstr):
    """Without the multipliers' term (lam_g = 0) the exact Hessian is the cost's: GN's."""
    import casadi as ca

    ctrl = create_controller("nmpc", {"solver": "sqp"})
    ClosedLoop(cstr, ctrl)
    ocp = ctrl.ocp
    V, P = ocp.nlp["x"], ocp.nlp["p"]
    H_exact = ca.Function("h", [V, P], [ca.hessian(ocp.nlp["f"], V)[0]])
    rng = np.random.default_rng(0)
    v, p = rng.uniform(-0.5, 0.5, ocp.n_var), rng.uniform(-1, 1, P.numel())
    gn = gauss_newton_hessian(ocp)(v, p, 1.0, np.zeros(ocp.lbg.size))
    exact = np.triu(np.array(H_exact(v, p)))
    assert np.allclose(np.array(gn), exact, rtol=1e-10, atol=1e-8)


def _first_failed_solve(plant, params, seed):
    """The inputs and solver of the first SQP solve that fails in a closed-loop run."""
    ctrl = create_controller("nmpc", {"solver": "sqp", "stats": "always", **params})
    loop = ClosedLoop(plant, ctrl)
    caught = []
    orig = chain.Bound.run

    def run(bound):
        inputs = [a.copy() for a in bound.inp]
        out = orig(bound)
        if bound.solver.name == "sqp" and not out[0] and not caught:
            caught.append((bound, inputs, out))
        return out

    chain.Bound.run = run
    try:
        loop.run(seed)
    finally:
        chain.Bound.run = orig
    return ctrl, caught


def test_gauss_newton_converges_where_the_exact_hessian_does_not():
    plant = create_plant("bioreactor", "unstable")
    # with HPIPM, the screening solve too (the QP solver whose QPs of the indefinite exact
    # Hessian fail here; qrqp's active set copes with this seed)
    ctrl, caught = _first_failed_solve(plant, {"hessian": "exact", "dual_tol": "absolute",
                                               "qp_solver": "hpipm",
                                               "screen_qp_solver": "same"}, 10000)
    assert caught, "the exact-Hessian SQP no longer fails on this seed: pick another case"
    bound, inputs, out = caught[0]
    assert out[1] == "Maximum_Iterations_Exceeded" and out[2] == 30
    sc = ctrl.chain.screen
    ocp = sc.sc.ocp if bound is sc.bound else ctrl.ocp
    names = ("x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0")
    arg = dict(zip(names, inputs, strict=True))
    gn = make_solver(ocp, "sqp", "hpipm", 30, 1e-6, True, hessian="gauss-newton").fn
    x_gn = np.array(gn(**arg)["x"]).ravel()
    stats = gn.stats()
    assert stats["success"] and stats["iter_count"] <= 10
    ipopt = make_solver(ocp, "ipopt", "hpipm", 200, 1e-9, True).fn
    x_ip = np.array(ipopt(**arg)["x"]).ravel()
    assert ipopt.stats()["success"]
    assert np.max(np.abs(x_gn - x_ip)) < 1e-5


def test_formulation_options_are_checked(cstr):
    for key, value in (("hessian", "bfgs"), ("scaling", "auto"), ("dual_tol", "relative")):
        with pytest.raises(ConfigError, match=key):
            create_controller("nmpc", {key: value})


def test_scaled_dual_tolerance_cuts_gauss_newton_iterations_not_the_plan(cstr):
    """Gauss-Newton converges linearly; the absolute 1e-6 on a gradient whose curvature is
    cost_scale = 2e4 (CSTR) asks for steps of 5e-11: the scaled tolerance stops earlier, at
    closed loops that agree to the tolerance (measured, seed 10000: 197 -> 75 iterations in
    130 steps, applied inputs within 1.2e-3 l/min, 3e-5 of the input range; asserted half the
    iterations and 1e-4 of the range)."""
    runs = {}
    for dual_tol in ("absolute", "scaled"):
        ctrl = create_controller("nmpc", {"solver": "sqp", "hessian": "gauss-newton",
                                          "dual_tol": dual_tol, "stats": "always"})
        runs[dual_tol] = ClosedLoop(cstr, ctrl).run(10000)
        assert ctrl.ocp.cost_scale == pytest.approx(2e4)
        assert not any(i["fallback"] for i in runs[dual_tol].info)
    iters = {k: sum(i["iter"] for i in r.info) for k, r in runs.items()}
    assert iters["scaled"] < 0.5 * iters["absolute"]
    span = float(np.max(cstr.u_max - cstr.u_min))
    assert np.max(np.abs(runs["scaled"].u - runs["absolute"].u)) < 1e-4 * span
