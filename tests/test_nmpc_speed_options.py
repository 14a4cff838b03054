"""NMPC speed options change the cost of a solve, not its result.

- ``eval_path = "compiled"``: the SQP on compiled NLP functions takes the iterations of the
  interpreted one to the same point (measured on the CSTR: identical to the last bit; asserted
  1e-9 in the scaled variables), and ``nlpsol`` reports its statistics as before.
- ``qp_solver``: ``qrqp`` and the default ``hpipm`` give the same closed loop within the
  solver tolerance where no constraint binds (measured, CSTR 6.5 min, seed 10000: inputs within
  1e-7 of the input range; asserted 1e-5).
- ``screen_qp_solver = "qrqp"``: the same for the screening solve alone (the full problem
  stays on HPIPM).
- ``solvers.shared_nlp`` (every solver's NLP): the same numbers to the last bit, fewer
  instructions where RK4 repeats itself.
- ``solver_options = {"qpsol_options": {...}}`` is merged into the QP solver's options (HPIPM
  keeps its stage structure: without it HPIPM refuses the problem) and does not move the
  solution beyond the tolerance.
- ``jacobian`` (the AD mode of the SQP's constraint Jacobian): every mode gives the same
  Jacobian to rounding; ``"auto"`` takes reverse mode where it saves a fifth of the
  instructions (RK4's model on the Van de Vusse reactor without constraint rows: measured
  31 k -> 19 k at horizon 10), CasADi's own choice elsewhere (the shipped Euler OCPs: the same
  solver as before), and the closed loop stays within the tolerance of CasADi's choice.
- the defaults converge on the test-only plants (an unstable, a lightly damped and a
  badly-scaled one) without the IPOPT retry in most steps and without a plan fallback.
"""

import casadi as ca
import numpy as np
import pytest
from plants_testonly import TESTONLY

from nmpcbench.controllers.nmpc.solvers import (
    REVERSE_GAIN,
    jacobian_mode,
    make_solver,
    shared_nlp,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import ClosedLoop, make_problem
from nmpcbench.plugins.registry import create_controller, create_plant

NAMES = ("x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0")


def _inputs_of_a_warm_solve(plant):
    """A built controller and the inputs its solver would get next, after a whole run."""
    ctrl = create_controller("nmpc", {"screening": "off", "retry": "none"})
    loop = ClosedLoop(plant, ctrl)
    loop.run(10000)
    chain = ctrl.chain
    return ctrl, dict(zip(NAMES, [a.copy() for a in chain.primary.inp], strict=True))


def test_compiled_nlp_functions_give_the_interpreted_solution(cstr):
    ctrl, arg = _inputs_of_a_warm_solve(cstr)
    ocp = ctrl.ocp
    out = {}
    for path in ("interpreted", "compiled"):
        s = make_solver(ocp, "sqp", "qrqp", 30, 1e-6, True, stats="always",
                        hessian="gauss-newton", dual_tol="scaled", eval_path=path).fn
        arg_cold = {**arg, "x0": arg["x0"] + 0.01}  # a few iterations, not zero
        res = s(**arg_cold)
        st = s.stats()
        assert st["success"], (path, st["return_status"])
        out[path] = (np.array(res["x"]).ravel(), st["iter_count"],
                     s.get_function("nlp_jac_fg").class_name())
    assert (out["interpreted"][2], out["compiled"][2]) == ("SXFunction", "External")
    assert out["compiled"][1] == out["interpreted"][1] >= 1
    assert np.max(np.abs(out["compiled"][0] - out["interpreted"][0])) < 1e-9


def test_compiled_path_follows_the_interpreted_override(cstr, monkeypatch):
    """``"auto"`` is interpreted where the environment asks for it (as in this suite)."""
    monkeypatch.setenv("NMPCBENCH_EVAL_PATH", "interpreted")
    ctrl = create_controller("nmpc", {"eval_path": "auto"})
    ClosedLoop(cstr, ctrl)
    assert ctrl.chain.primary.solver.fn.has_function("nlp_jac_fg")  # the SX oracle's
    with pytest.raises(ConfigError, match="eval_path"):
        create_controller("nmpc", {"eval_path": "jit"})


def test_qrqp_and_hpipm_give_the_same_closed_loop(cstr):
    u = {}
    for qp in ("qrqp", "hpipm"):
        ctrl = create_controller("nmpc", {"qp_solver": qp, "screen_qp_solver": "same"})
        run = ClosedLoop(cstr, ctrl).run(10000)
        assert not any(i["fallback"] for i in run.info)
        u[qp] = run.u
    assert np.max(np.abs(u["qrqp"] - u["hpipm"])) < 1e-5 * float(np.max(cstr.u_max - cstr.u_min))


def test_screening_on_qrqp_keeps_the_closed_loop(cstr):
    """``screen_qp_solver``: the screening solve on qrqp, the full problem on HPIPM; the same
    plans within the tolerance (as qrqp against hpipm above)."""
    u = {}
    for qp in ("same", "qrqp"):
        ctrl = create_controller("nmpc", {"screen_qp_solver": qp})
        run = ClosedLoop(cstr, ctrl).run(10000)
        assert not any(i["fallback"] for i in run.info)
        assert {i["screen"] for i in run.info} == {"kept"}  # the screening solve ran
        names = (ctrl.chain.screen.bound.solver.fn.name(), ctrl.chain.primary.solver.fn.name())
        assert names == ({"same": "nmpc_sqp_hpipm", "qrqp": "nmpc_sqp_qrqp"}[qp],
                         "nmpc_sqp_hpipm")
        u[qp] = run.u
    assert np.max(np.abs(u["qrqp"] - u["same"])) < 1e-5 * float(np.max(cstr.u_max - cstr.u_min))
    with pytest.raises(ConfigError, match="screen_qp_solver"):
        create_controller("nmpc", {"screen_qp_solver": "daqp"})


def test_qp_options_are_merged_into_the_qp_solvers_own(cstr):
    ctrl, arg = _inputs_of_a_warm_solve(cstr)
    x = {}
    for mode in ("balance", "speed_abs"):
        s = make_solver(ctrl.ocp, "sqp", "hpipm", 30, 1e-6, True, stats="always",
                        hessian="gauss-newton", dual_tol="scaled",
                        extra={"qpsol_options": {"hpipm": {"mode": mode}}}).fn
        x[mode] = np.array(s(**{**arg, "x0": arg["x0"] + 0.01})["x"]).ravel()
        assert s.stats()["success"]
    assert np.max(np.abs(x["balance"] - x["speed_abs"])) < 1e-5


@pytest.mark.parametrize("name", sorted(TESTONLY))
def test_defaults_converge_on_the_testonly_plants(name):
    plant = TESTONLY[name]()
    run = ClosedLoop(plant, create_controller("nmpc")).run(10000)
    sources = [i["source"] for i in run.info]
    assert sources.count("primary") >= 0.9 * len(sources), (name, set(sources))
    assert not {"plan_fallback", "hold"} & set(sources)


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_shared_subexpressions_give_the_same_numbers(method):
    """``solvers.shared_nlp``: the cost, constraints and their derivatives bit for bit as the
    OCP's own NLP; fewer instructions where the model repeats itself (RK4's stages)."""
    plant = create_plant("van_de_vusse", "setpoint")
    problem = make_problem(plant, duration=20 * plant.dt,
                           model=plant.discretize(plant.dt, method, 2))
    ctrl = create_controller("nmpc", {"horizon": 10, "screening": "off", "retry": "none"})
    ctrl.build(problem)
    nlp = ctrl.ocp.nlp
    shared = shared_nlp(nlp)
    x, p = nlp["x"], nlp["p"]

    def fn(n):
        return ca.Function("f", [x, p], [n["f"], n["g"], ca.jacobian(n["g"], x),
                                         ca.gradient(n["f"], x)])

    plain, cse = fn(nlp), fn(shared)
    rng = np.random.default_rng(0)
    for _ in range(3):
        xv, pv = rng.uniform(-0.5, 0.5, x.numel()), rng.uniform(0.0, 1.0, p.numel())
        for a, b in zip(plain(xv, pv), cse(xv, pv), strict=True):
            np.testing.assert_array_equal(np.array(a), np.array(b))
    assert cse.n_instructions() <= plain.n_instructions()
    if method == "rk4":
        assert cse.n_instructions() < 0.9 * plain.n_instructions()


def _vdv_rk4_controller(params):
    """The Van de Vusse NMPC (horizon 10) on an RK4 prediction model, built."""
    plant = create_plant("van_de_vusse", "setpoint")
    model = plant.discretize(plant.dt, "rk4", 2)
    problem = make_problem(plant, duration=20 * plant.dt, model=model)
    ctrl = create_controller("nmpc", {"horizon": 10, **params})
    ctrl.build(problem)
    return plant, model, ctrl


def test_jacobian_modes_give_the_same_jacobian():
    """Forward, reverse and CasADi's own mode: the same ``nlp_jac_fg`` to rounding. ``"auto"``
    chooses reverse on the RK4 OCP without constraint rows (the screening problem: fewer
    instructions) and builds it in the SQP, CasADi's own (forward) with the plant's constraint
    rows (each row one more reverse sweep through the model: measured 32 k forward, 42 k
    reverse)."""
    _, _, full = _vdv_rk4_controller({"screening": "off", "retry": "none"})
    assert jacobian_mode(shared_nlp(full.ocp.nlp), "auto") == "casadi"
    _, _, ctrl = _vdv_rk4_controller({"constraints": "none", "retry": "none"})
    ocp = ctrl.ocp
    assert jacobian_mode(shared_nlp(ocp.nlp), "auto") == "reverse"
    assert jacobian_mode(shared_nlp(ocp.nlp), "forward") == "forward"
    fns = {m: make_solver(ocp, "sqp", "qrqp", 30, 1e-6, True, hessian="gauss-newton",
                          jacobian=m).fn.get_function("nlp_jac_fg")
           for m in ("casadi", "forward", "reverse", "auto")}
    size = {m: f.n_instructions() for m, f in fns.items()}
    assert size["auto"] == size["reverse"] <= REVERSE_GAIN * size["forward"]
    assert size["casadi"] == size["forward"]  # CasADi's heuristic: forward on this OCP
    rng = np.random.default_rng(1)
    xv = rng.uniform(-0.5, 0.5, ocp.n_var)
    pv = rng.uniform(0.0, 1.0, ocp.nlp["p"].numel())
    ref = [np.array(a) for a in fns["casadi"](xv, pv)]
    for m in ("forward", "reverse", "auto"):
        for a, b in zip(ref, fns[m](xv, pv), strict=True):
            np.testing.assert_allclose(np.array(b), a, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def test_jacobian_auto_keeps_the_closed_loop():
    """The RK4 model's closed loop with ``jacobian = "auto"`` (reverse) and ``"casadi"``
    (forward): the same SQP iterations and inputs within the tolerance (measured 1e-13 of the
    input range); a bad mode is refused."""
    runs = {}
    for mode in ("casadi", "auto"):
        plant, model, ctrl = _vdv_rk4_controller({"jacobian": mode, "stats": "always"})
        runs[mode] = ClosedLoop(plant, ctrl, duration=40 * plant.dt, model=model).run(10000)
        assert not any(i["fallback"] for i in runs[mode].info)
    assert ([i["iter"] for i in runs["auto"].info]
            == [i["iter"] for i in runs["casadi"].info])
    du = np.max(np.abs(runs["auto"].u - runs["casadi"].u) / (plant.u_max - plant.u_min))
    assert du < 1e-7
    with pytest.raises(ConfigError, match="jacobian"):
        create_controller("nmpc", {"jacobian": "central"})


@pytest.mark.parametrize("name, case", [("cstr", "6.5min"), ("cart_pole", "stabilize")])
def test_jacobian_auto_keeps_casadis_choice_on_euler_ocps(name, case):
    """The shipped (Euler) OCPs, full and screening: reverse mode saves too little, "auto" is
    CasADi's choice (the solvers of before)."""
    ctrl = create_controller("nmpc", {"horizon": 20})
    ClosedLoop(create_plant(name, case), ctrl)
    ocps = [ctrl.ocp] + ([ctrl.chain.screen.sc.ocp] if ctrl.chain.screen is not None else [])
    assert [jacobian_mode(shared_nlp(o.nlp), "auto") for o in ocps] == ["casadi"] * len(ocps)
