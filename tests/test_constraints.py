"""State and output constraints: violation metrics, the hard-constraint failure, the rollout's
constraint term (CACC's numpy and fused loops included) and how NMPC honours them."""

import casadi as ca
import numpy as np
import pytest
from conftest import ConstantController

from nmpcbench.compute.rollout import Rollout
from nmpcbench.core.constraints import Constraint, violation, violation_metrics
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.model import Plant, Signal
from nmpcbench.core.noise import NoiseModel
from nmpcbench.core.outcome import classify
from nmpcbench.core.reference import Reference
from nmpcbench.core.simulate import ClosedLoop, controller_rng, make_problem, simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def twin(constraints=(), ref=1.0, duration=5.0):
    """A double integrator with damping: dp/dt = v, dv/dt = -v + F; p measured, no noise."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], -x[1] + u[0])])
    h = ca.Function("h", [x], [x[0]])
    return Plant(
        name="twin", case="default", problem_id="twin", description="damped double integrator",
        states=(Signal("p", "m"), Signal("v", "m/s")), inputs=(Signal("F", "N"),),
        outputs=(Signal("p_meas", "m"),), f=f, h=h, G=np.zeros((2, 0)),
        process_noise=NoiseModel("gaussian", ()),
        measurement_noise=NoiseModel("gaussian", (0.0,)),
        u_min=[-2.0], u_max=[2.0], x_min=[-3.0, -5.0], x_max=[3.0, 5.0], dt=0.1,
        duration=duration, x0=[0.0, 0.0], u0=[0.0], x_hat0=[0.0, 0.0], P0=[1e-4, 1e-4],
        time_unit="s", reference=Reference.constant((0,), ref, report_unit="m"),
        success_band=(0.05,), constraints=tuple(constraints))


def test_violation_metrics_on_a_hand_made_trajectory():
    plant = twin((Constraint("p", -0.5, 0.8, "soft", unit="m"),
                  Constraint("v", upper=1.0, kind="hard", unit="m/s"),
                  Constraint("p_meas", lower=-1.0, kind="soft", on="output")))
    # p: 0, 0.9 (+0.1), 1.2 (+0.4), -0.7 (-0.2 below), 0; v: 0, 1.5 (+0.5), 0.5, 0, 0
    X = np.array([[0.0, 0.0], [0.9, 1.5], [1.2, 0.5], [-0.7, 0.0], [0.0, 0.0]])
    v = violation(plant, X)
    assert np.allclose(v, [[0, 0, 0], [0.1, 0.5, 0], [0.4, 0, 0], [0.2, 0, 0], [0, 0, 0]])
    scale = [c.scale for c in plant.constraints]
    # defaults: half the plausible box of a state; an output's finite bound's magnitude
    assert scale == [3.0, 5.0, 1.0]
    cons = [c.describe() for c in plant.constraints]
    m = violation_metrics(v, cons, dt=0.1, convention="sum")
    assert m["viol_p_soft_steps"] == 3 and m["viol_v_hard_steps"] == 1
    assert m["viol_p_soft_max"] == pytest.approx(0.4) and m["viol_v_hard_max"] == 0.5
    assert m["viol_p_soft_integral"] == pytest.approx(0.7)
    assert m["viol_p_meas_soft_steps"] == 0 and m["viol_p_meas_soft_integral"] == 0
    assert m["viol_steps"] == 3  # samples with any violation
    assert m["viol_max"] == pytest.approx(max(0.4 / 3, 0.5 / 5))
    assert m["viol_integral"] == pytest.approx(0.7 / 3 + 0.5 / 5)
    mi = violation_metrics(v, cons, dt=0.1, convention="integral")
    assert mi["viol_p_soft_integral"] == pytest.approx(0.07)
    assert mi["viol_p_soft_steps"] == 3 and mi["viol_p_soft_max"] == pytest.approx(0.4)
    # a state that is not finite makes every violation metric NaN
    v[4, 0] = np.nan
    assert np.isnan(violation_metrics(v, cons, 0.1)["viol_max"])


def test_a_hard_violation_is_a_failure_and_metrics_come_from_the_run():
    soft = twin((Constraint("p", upper=0.5, kind="soft", unit="m"),))
    hard = twin((Constraint("p", upper=0.5, kind="hard", unit="m"),))
    for plant, outcome in ((soft, "off_target"), (hard, "constraint")):
        run = simulate(plant, ConstantController([0.2], needs_true_state=True), 0)
        # p(t) rises past 0.5 m under the constant force (F = 0.2: p -> 0.2 t - 0.2 (1 - e^-t))
        assert run.violation.shape == (run.t.size, 1)
        assert np.allclose(run.violation[:, 0], np.maximum(run.x[:, 0] - 0.5, 0.0))
        assert classify(run, plant) == outcome
        m = evaluate(run, "sum")
        assert m["viol_steps"] == np.sum(run.x[:, 0] > 0.5) > 0
        assert m["viol_p_" + plant.constraints[0].kind + "_max"] == pytest.approx(
            run.x[:, 0].max() - 0.5)
    # within the bound, the hard plant's run succeeds
    ok = twin((Constraint("p", upper=1.5, kind="hard", unit="m"),))
    from nmpcbench.core.outcome import classify as cl
    run = simulate(ok, create_controller("nmpc", {"estimator": "true", "horizon": 20}), 0)
    assert cl(run, ok) == "success"


def test_rollout_constraint_term_matches_a_hand_computation():
    plant = twin((Constraint("p", -0.2, 0.3, "soft", unit="m"),
                  Constraint("v", upper=0.4, kind="hard")))
    model = plant.discretize()
    rng = np.random.default_rng(0)
    N, Tp = 6, 8
    x0 = rng.uniform(-0.5, 0.5, (N, 2))
    U = rng.uniform(-2, 2, (N, Tp, 1))
    q_con = np.array([3.0, 7.0])
    out = Rollout(model, Tp, N)(x0=x0, U=U, q_con=q_con)
    X = out["X"]
    v_p = np.maximum(np.maximum(-0.2 - X[:, :, 0], X[:, :, 0] - 0.3), 0)
    v_v = np.maximum(X[:, :, 1] - 0.4, 0)
    want = (3.0 * v_p + 7.0 * v_v).sum(axis=1)
    assert np.sum(want > 0) >= N // 2  # most samples leave the bounds somewhere
    assert np.allclose(out["terms"][:, 5], want, rtol=1e-13)
    assert np.allclose(out["J"], out["terms"].sum(axis=1))
    b = Rollout(model, Tp, N).bind("interpreted")  # the buffers carry q_con too
    b.x0[...], b.U[...], b.q_con[...] = x0, U, q_con
    b()
    assert np.allclose(b.terms[:, 5], want, rtol=1e-13)
    assert Rollout(twin().discretize(), Tp, N).bind("interpreted").q_con is None


@pytest.mark.parametrize("params", [{"variant": "robust"}, {"variant": "paper", "w_con": 2.0}])
def test_cacc_constraint_term_in_numpy_and_fused_loops(params):
    """The constraint term is normalized by the worst ant like eqs. 14-17 (eq. 13), in the
    joint (paper) and sequential (robust) couplings, and both inner loops agree."""
    base = create_plant("cstr", "6.5min")
    plant = base.with_constraints((Constraint("T", upper=446.0, kind="soft", unit="K"),))
    problem = make_problem(plant)
    y = np.asarray(plant.h(plant.x0)).ravel()
    steps = {}
    for loop in ("numpy", "fused"):
        c = create_controller("cacc", dict(params, inner_loop=loop))
        c.build(problem)
        assert c.settings.w_con > 0
        c.reset(controller_rng(0))
        steps[loop] = c.step(0, y)
    a, b = steps["numpy"], steps["fused"]
    assert np.allclose(a.u, b.u, rtol=0, atol=1e-8 * 40)
    assert np.isclose(a.info["J_min_last"], b.info["J_min_last"], rtol=1e-8)
    # the term changes the search: without it the same stream gives another step
    off = create_controller("cacc", dict(params, w_con=0.0, inner_loop="numpy"))
    off.build(problem)
    off.reset(controller_rng(0))
    assert not np.isclose(off.step(0, y).info["J_min_last"], a.info["J_min_last"])


@pytest.mark.parametrize("solver", ["sqp", "ipopt", "fatrop", "rti"])
def test_nmpc_keeps_a_soft_bound_that_it_would_cross_without_constraints(solver):
    """The set point (1 m) lies beyond the soft bound (0.8 m): with the plant's constraints
    NMPC stops at the bound (the exact penalty), without them it goes to the set point."""
    plant = twin((Constraint("p", upper=0.8, kind="soft", unit="m"),))
    runs = {}
    for mode in ("soft", "hard", "none"):
        c = create_controller("nmpc", {"horizon": 20, "estimator": "true", "solver": solver,
                                       "constraints": mode})
        runs[mode] = simulate(plant, c, 0)
        sources = {i["source"] for i in runs[mode].info}
        assert sources == {"primary"}, (mode, sources)  # no fallback needed
    for mode in ("soft", "hard"):
        assert runs[mode].x[:, 0].max() <= 0.8 + 1e-6, mode
        assert runs[mode].x[-1, 0] == pytest.approx(0.8, abs=1e-4)
    assert runs["none"].x[:, 0].max() > 1.0 and runs["none"].x[-1, 0] == pytest.approx(1.0,
                                                                                     abs=1e-3)
    # an output constraint works the same way
    out = twin((Constraint("p_meas", upper=0.8, kind="soft", on="output"),))
    run = simulate(out, create_controller("nmpc", {"horizon": 20, "estimator": "true",
                                                   "solver": solver}), 0)
    assert run.x[:, 0].max() <= 0.8 + 1e-6


def test_nmpc_stalled_sqp_steps_are_ipopt_optima():
    """Where SQP stops on a too small step at an active state constraint, its point is the
    NLP's optimum (IPOPT from the same problem agrees to the tolerance 1e-6, scaled)."""
    from nmpcbench.controllers.nmpc import chain

    plant = twin((Constraint("p", upper=0.8, kind="hard", unit="m"),))
    c = create_controller("nmpc", {"horizon": 20, "estimator": "true", "constraints": "hard",
                                   "stats": "always"})
    loop = ClosedLoop(plant, c)
    checked = []
    original = chain.Bound.run

    def run(self):
        ok, status, iters = original(self)
        if status == "Search_Direction_Becomes_Too_Small" and len(checked) < 3:
            assert ok
            ip = ca.nlpsol("check", "ipopt", c.ocp.nlp, {"print_time": False, "ipopt": {
                "print_level": 0, "sb": "yes", "tol": 1e-12}})
            sol = ip(x0=self.inp[0], p=self.inp[1], lbx=self.inp[2], ubx=self.inp[3],
                     lbg=self.inp[4], ubg=self.inp[5])
            checked.append(np.max(np.abs(np.asarray(sol["x"]).ravel() - self.out[0])))
        return ok, status, iters

    chain.Bound.run = run
    try:
        loop.run(0)
    finally:
        chain.Bound.run = original
    assert checked and max(checked) < 1e-6  # the solvers' tolerance


def test_sampling_controllers_pay_for_predicted_violations():
    """MPPI's and PF-MPC's costs include the constraint term: with it the soft bound holds
    far better than without (the same seeds)."""
    plant = twin((Constraint("p", upper=0.8, kind="soft", unit="m"),))
    for name in ("mppi", "pfmpc"):
        peak = {}
        for w in (0.0, 1e3):
            runs = [simulate(plant, create_controller(name, {"horizon": 20, "estimator":
                                                             "true", "constraint_weight": w}),
                             s) for s in range(3)]
            peak[w] = np.mean([r.violation.max() for r in runs])
        assert peak[0.0] > 0.1 and peak[1e3] < 0.25 * peak[0.0], (name, peak)


def test_tables_show_violation_columns_only_where_the_plant_has_constraints(tmp_path):
    import robust_helpers  # noqa: F401 (registers lin_t, which has no constraints)

    from nmpcbench.report.tables import render
    from nmpcbench.study.load import load_study
    from nmpcbench.study.runner import load_records, run_study
    from nmpcbench.study.summary import summarize

    path = tmp_path / "s.toml"
    path.write_text("""
[study]
runs = 2
imports = ["robust_helpers", "study_helpers"]
[[variant]]
label = "linear"
plant = "lin_t"
[[variant]]
label = "CSTR"
plant = "cstr"
duration = 0.5
overrides = { x0 = [0.06, 462.0], x_hat0 = [0.06, 462.0] }
[[controller]]
name = "dither"
""")
    study = load_study(path)
    run_study(study, tmp_path / "out", workers=1, progress=False)
    summary = summarize(study, load_records(tmp_path / "out", study))
    linear, cstr = summary.comparisons
    assert linear.constraints == () and cstr.constraints
    md = render(summary, "md")
    lin_part, cstr_part = md.split("## CSTR")
    assert "viol." not in lin_part and "hard failures" not in lin_part
    assert "viol. steps" in cstr_part and "T ≤ 460 K (soft) max [K]" in cstr_part
    cell = cstr.cell("dither")
    soft = next(v for v in cell.violations if v.key == "T_soft")
    assert soft.max.n == 2 and soft.max.mean >= 2.0  # x0 at 462 K: 2 K above the soft bound
    assert cell.stat("viol_T_soft_max") is soft.max


@pytest.mark.parametrize("solver", ["sqp", "ipopt"])
def test_nmpc_screening_solves_the_full_problem_only_where_a_constraint_binds(solver):
    """Screening (the problem without constraints first) changes nothing but the work: where
    the bound (0.8 m) is far from the set point (0.5 m) every step keeps the reduced plan;
    where it binds (set point 1 m) the full problem is solved, and screening pauses while the
    constraint stays active. The inputs equal those of the full problem solved every step, to
    the solvers' tolerance (IPOPT's barrier keeps its full solutions ~1e-4 of the input range
    inside the inactive rows)."""
    tol = {"sqp": 1e-6, "ipopt": 1e-3}[solver]
    for ref, expected in ((0.5, {"kept"}), (1.0, {"violates", "skipped"})):
        plant = twin((Constraint("p", upper=0.8, kind="soft", unit="m"),), ref=ref)
        runs = {s: simulate(plant, create_controller("nmpc", {
            "horizon": 20, "estimator": "true", "solver": solver, "screening": s}), 0)
            for s in ("on", "off")}
        np.testing.assert_allclose(runs["on"].u, runs["off"].u, rtol=0, atol=tol * 4)
        assert {i["screen"] for i in runs["on"].info} == expected
        assert all("screen" not in i for i in runs["off"].info)
        assert {i["source"] for i in runs["on"].info} == {"primary"}
    # a plant without constraints has nothing to screen
    run = simulate(twin(ref=0.5), create_controller("nmpc", {"horizon": 20,
                                                             "estimator": "true"}), 0)
    assert all("screen" not in i for i in run.info)
