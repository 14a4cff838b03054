"""General path constraints g(x, u), terminal constraints and a weight per soft constraint: in
the NMPC plan (every solver of the stage layout, screening), in the simulator's violations and
metrics, from a study file, and the bad inputs refused at load."""

import numpy as np
import pytest
from bad_input_helpers import assert_refused_at_load
from plants_testonly import hot_process, oscillator

import nmpcbench as nb
from nmpcbench.core.constraint_overrides import overridden
from nmpcbench.core.constraints import Constraint, violation_metrics
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

#: p + 0.05 u <= 0.28 (hard): at the set point p = 0.3 (u = 1.2) it would be 0.36
G_PATH = Constraint("g", upper=0.28, kind="hard", on="expression", expr="p + 0.05 * u")
#: the plan's last position in [0.25, 0.26] m (hard)
P_END = Constraint("p", lower=0.25, upper=0.26, kind="hard", terminal=True)


def _plan(plant, params, steps=1):
    """The controller after ``steps`` closed-loop steps on the true state (noise-free)."""
    ctrl = create_controller("nmpc", {"estimator": "true", "horizon": 20,
                                      "constraints": "as_declared", **params})
    ClosedLoop(plant, ctrl)
    ctrl.reset(np.random.default_rng(0))
    model, x = plant.discretize(), plant.x0.copy()
    for k in range(steps):
        u = ctrl.step(k, x).u
        x = model.step(x, u)
    return ctrl


def _g_along(ctrl):
    X, U = ctrl.chain.plan_states, ctrl.chain.plan
    return X[1:, 0] + 0.05 * U[:, 0]  # g(x_{i+1}, u_i), i = 0..N-1


def test_hard_path_constraint_is_kept_by_the_plan():
    plant = oscillator().with_constraints((G_PATH,))
    for steps in (1, 40):
        g = _g_along(_plan(plant, {}, steps))
        assert np.all(g <= 0.28 + 1e-6), g
        assert np.max(g) > 0.28 - 1e-3  # active: the constraint decides the plan
    free = _g_along(_plan(oscillator(), {}, 40))
    assert np.max(free) > 0.3  # without it the plan goes past the bound


def test_terminal_constraint_is_met_at_the_end_of_the_plan():
    plant = oscillator().with_constraints((P_END,))
    ctrl = _plan(plant, {}, 30)
    X = ctrl.chain.plan_states
    assert 0.25 - 1e-6 <= X[-1, 0] <= 0.26 + 1e-6
    assert X[-2, 0] > 0.26 + 1e-3  # only the end is held below the set point
    free = _plan(oscillator(), {}, 30).chain.plan_states
    assert free[-1, 0] > 0.28


def test_soft_terminal_constraint_is_met_where_it_can_be():
    plant = oscillator().with_constraints((Constraint("p", upper=0.26, terminal=True),))
    X = _plan(plant, {"constraints": "soft"}, 30).chain.plan_states
    assert X[-1, 0] <= 0.26 + 1e-4


@pytest.mark.parametrize("params", [
    {"solver": "ipopt"}, {"solver": "fatrop"}, {"qp_solver": "qrqp"}, {"screening": "off"},
])
def test_every_solver_of_the_stage_layout_finds_the_same_plan(params):
    """SQP with HPIPM (the default, the stage layout with a larger last stage) against IPOPT,
    fatrop, an unstructured QP solver and no screening."""
    plant = oscillator().with_constraints((G_PATH, P_END, Constraint("v", upper=0.5)))
    ref = _plan(plant, {}, 10)
    other = _plan(plant, params, 10)
    # the last input moves only v(k+N) and the rate cost: weakly determined, so looser
    np.testing.assert_allclose(other.chain.plan[:-1], ref.chain.plan[:-1], atol=5e-4)
    np.testing.assert_allclose(other.chain.plan[-1], ref.chain.plan[-1], atol=3e-2)
    np.testing.assert_allclose(other.chain.plan_states[:-1, 0], ref.chain.plan_states[:-1, 0],
                               atol=1e-4)
    assert 0.25 - 1e-6 <= other.chain.plan_states[-1, 0] <= 0.26 + 1e-6


def test_screening_lifts_plans_that_keep_every_constraint():
    """A bound the plan never reaches: screening keeps the reduced plan, and it is the full
    problem's solution (the same closed loop as without screening)."""
    plant = oscillator().with_constraints((Constraint("g", upper=5.0, on="expression",
                                                      expr="p + 0.05 * u"),
                                           Constraint("p", upper=2.0, terminal=True)))
    runs, screens = {}, {}
    for screening in ("on", "off"):
        ctrl = create_controller("nmpc", {"estimator": "true", "screening": screening})
        runs[screening] = ClosedLoop(plant, ctrl).run(seed=3)
        screens[screening] = [i.get("screen") for i in runs[screening].info]
    assert screens["on"].count("kept") > len(screens["on"]) // 2
    np.testing.assert_allclose(runs["on"].u, runs["off"].u, atol=1e-6)


def test_weight_of_a_soft_constraint_sets_how_far_it_is_violated():
    """p <= 0.2 m below the set point 0.3 m: with its own small weight the loop tracks the set
    point through the bound; with a large one it stays at the bound (but for the swing of
    the start)."""
    m = {}
    for w in (0.1, 1e4):
        plant = oscillator().with_constraints((Constraint("p", upper=0.2, weight=w),))
        run = ClosedLoop(plant, create_controller("nmpc", {"estimator": "true"})).run(seed=0)
        m[w] = evaluate(run)
    assert m[0.1]["viol_p_soft_max"] > 0.09  # ~ the set point's 0.1 m above the bound
    assert m[1e4]["viol_p_soft_max"] < 0.5 * m[0.1]["viol_p_soft_max"]
    assert m[1e4]["viol_p_soft_integral"] < 0.05 * m[0.1]["viol_p_soft_integral"]


def test_own_weight_equal_to_the_default_is_the_same_problem():
    plant = oscillator().with_constraints((Constraint("p", upper=0.2),))
    same = oscillator().with_constraints((Constraint("p", upper=0.2, weight=1e4),))
    a = ClosedLoop(plant, create_controller("nmpc", {"estimator": "true"})).run(seed=0)
    b = ClosedLoop(same, create_controller("nmpc", {"estimator": "true"})).run(seed=0)
    np.testing.assert_allclose(a.u, b.u, atol=1e-8)


def test_simulator_measures_every_constraint_on_the_true_state():
    """g(x(t_k), u(k-1)) with u(-1) = u0 on the true trajectory, a terminal constraint at t_K
    only; the metric keys follow viol_<key>_<q>."""
    plant = hot_process().with_constraints((
        Constraint("heat", upper=300.0, on="expression", expr="q - u + 250", kind="soft"),
        Constraint("T", upper=1019.0, terminal=True, kind="soft")))
    run = ClosedLoop(plant, create_controller("nmpc", {})).run(seed=1)
    u_before = np.vstack([plant.u0, run.u])
    g = run.x[:, 1] - u_before[:, 0] + 250
    np.testing.assert_allclose(run.violation[:, 0], np.maximum(g - 300, 0), atol=1e-9)
    assert np.all(run.violation[:-1, 1] == 0)
    assert run.violation[-1, 1] == pytest.approx(max(run.x[-1, 0] - 1019.0, 0), abs=1e-9)
    assert run.violation[-1, 1] > 0  # the loop tracks 1020 K, so the end is above 1019 K
    m = evaluate(run)
    for key in ("heat_soft", "T_terminal_soft"):
        assert f"viol_{key}_max" in m and f"viol_{key}_steps" in m
    assert m["viol_T_terminal_soft_steps"] == 1
    assert m["viol_heat_soft_max"] == pytest.approx(float(run.violation[:, 0].max()))
    v = violation_metrics(run.violation, [c.describe() for c in plant.constraints],
                          float(run.t[1]))
    assert v["viol_steps"] == float(np.sum(np.any(run.violation > 0, axis=1)))


def test_hard_expression_violated_in_the_run_fails_it():
    plant = oscillator().with_constraints((Constraint("g", upper=0.28, on="expression",
                                                      expr="p + 0.05 * u", kind="hard"),))
    run = ClosedLoop(plant, create_controller("nmpc", {"constraints": "none",
                                                       "estimator": "true"})).run(seed=0)
    assert run.violation[:, 0].max() > 0
    assert classify(run, plant) == "constraint"


# ------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("cons, match", [
    (Constraint("g", upper=1.0, on="expression", expr="p + w"), "unknown symbol 'w'"),
    (Constraint("g", upper=1.0, on="expression", expr="p * u", terminal=True),
     "uses the input"),
    (Constraint("u", upper=1.0, terminal=True), "terminal constraint on the input"),
    (Constraint("x3", upper=1.0), "no state of that name"),
])
def test_bad_constraints_of_a_plant_are_refused(cons, match):
    with pytest.raises(ConfigError, match=match):
        oscillator().with_constraints((cons,))


@pytest.mark.parametrize("kwargs, match", [
    ({"weight": 0.0}, "weight"), ({"weight": -1.0}, "weight"),
    ({"on": "expression"}, "needs expr"),
])
def test_bad_constraint_fields_are_refused(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        Constraint("p", upper=1.0, **kwargs)


def test_study_overrides_set_weights_and_terminal_constraints():
    plant = create_plant("van_de_vusse", None, "gaussian")
    out = overridden(plant, {"T": {"max": 130.0, "kind": "soft", "weight": 100},
                             "cB": {"min": 0.9, "terminal": True}})
    soft_T = next(c for c in out if c.key == "T_soft")
    assert soft_T.upper == 130.0 and soft_T.weight == 100.0
    end = next(c for c in out if c.key == "cB_terminal_soft")
    assert end.terminal and end.lower == 0.9
    assert len(out) == len(plant.constraints) + 1


STUDY = """
[study]
name = "cons"
runs = 1
[[variant]]
plant = "van_de_vusse"
duration = 0.05
overrides = {{ constraints = {{ {cons} }} }}
[[controller]]
name = "nmpc"
"""


@pytest.mark.parametrize("cons, match", [
    ("T = { max = 140, kind = 'soft', weight = 0 }", "weight"),
    ("T = { max = 140, kind = 'soft', weight = -5 }", "weight"),
    ("Tx = { max = 140 }", "no state or output 'Tx'"),
    ("F_V = { max = 20, terminal = true }", "no state or output"),
    ("'F/V' = { max = 20, terminal = true }", "terminal constraint on the input"),
])
def test_bad_constraints_in_a_study_are_refused_at_load(tmp_path, capsys, cons, match):
    path = tmp_path / "bad.toml"
    path.write_text(STUDY.format(cons=cons))
    assert_refused_at_load(path, tmp_path / "out", capsys, match)


def test_a_study_runs_with_a_weighted_soft_constraint(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(STUDY.format(cons="T = { max = 114.0, kind = 'soft', weight = 100 }, "
                                      "cB = { min = 0.5, terminal = true }"))
    res = nb.run_study(path, tmp_path / "out", workers=1, plots=False)
    recorded = {c["key"]: c for c in res.records[0]["plant"]["constraints"]}
    assert recorded["T_soft"]["weight"] == 100.0 and recorded["T_soft"]["upper"] == 114.0
    assert recorded["cB_terminal_soft"]["terminal"] is True
    assert "weight" not in recorded["T_hard"]  # a constraint without its own weight
    assert {"viol_T_soft_max", "viol_cB_terminal_soft_steps"} <= set(res.runs.columns)


def test_rollout_penalizes_expression_and_terminal_constraints():
    """The sampling controllers' constraint term: q_c v_c(x(i+1), u(i)) along the prediction,
    a terminal constraint on x(Tp) only (checked against the model stepped by hand); the
    shipped weights are a constraint's own weight over its scale."""
    from nmpcbench.compute.rollout import TERMS, Rollout
    from nmpcbench.controllers.weights import constraint_weights

    plant = oscillator().with_constraints((
        Constraint("g", upper=0.1, on="expression", expr="p + 0.5 * u", scale=1.0),
        Constraint("v", lower=0.2, terminal=True, weight=7.0, scale=2.0)))
    np.testing.assert_allclose(constraint_weights(plant, 3.0), [3.0, 3.5])
    model = plant.discretize()
    ro = Rollout(model, 5, 4, path="interpreted")
    rng = np.random.default_rng(2)
    x0, U = rng.normal(size=(4, 2)), rng.uniform(-2, 2, size=(4, 5, 1))
    q = np.array([2.0, 5.0])
    out = ro(x0=x0, U=U, q_con=q)
    for j in range(4):
        x, want = x0[j], 0.0
        for i in range(5):
            u = U[j, i, 0]
            x = model.step(x, np.array([u]))
            want += q[0] * max(x[0] + 0.5 * u - 0.1, 0.0)
        want += q[1] * max(0.2 - x[1], 0.0)
        assert out["terms"][j, TERMS.index("constraint")] == pytest.approx(want, rel=1e-12)
    assert np.any(out["terms"][:, TERMS.index("constraint")] > 0)
