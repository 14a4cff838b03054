"""Multi-stage robust NMPC (``NMPC.Config.robust``, controllers/nmpc/multistage.py) on do-mpc's
CSTR example (the plant case van_de_vusse/dompc): the scenario tree's size and
non-anticipativity, the scenario models, robustness under do-mpc's mismatch case where the
nominal NMPC fails, and bad input refused at load."""

import textwrap

import numpy as np
import pytest
from bad_input_helpers import assert_refused_at_load

from nmpcbench.controllers.nmpc.multistage import Robust, scenario_models, stage_inputs
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import ClosedLoop, controller_rng, make_problem
from nmpcbench.plugins.registry import create_controller, create_plant

#: studies/dompc_cstr.toml's controller parameters (do-mpc's weights, see the study)
PARAMS = {"estimator": "true", "horizon": 20, "q": 3.6e-5, "r": [0.09025, 0.0180625],
          "constraints": "as_declared", "constraint_weight": 100.0,
          "constraint_weight_sq": 1e-4, "tol": 1e-8}
TREE = {"parameters": {"alpha": [1.0, 1.05, 0.95], "beta": [1.0, 1.1, 0.9]}, "horizon": 1}


def _built(robust, horizon=6):
    plant = create_plant("van_de_vusse", "dompc")
    problem = make_problem(plant, model=plant.discretize(None, "rk4", 2))
    ctrl = create_controller("nmpc", {**PARAMS, "horizon": horizon, "robust": robust})
    ctrl.build(problem)
    ctrl.reset(controller_rng(0))
    return plant, ctrl


def test_scenario_models_are_the_plant_rebuilt_with_each_combination():
    plant = create_plant("van_de_vusse", "dompc")
    problem = make_problem(plant, model=plant.discretize(None, "rk4", 2))
    rob = Robust.parse(TREE)
    models = scenario_models(problem, rob)
    assert len(models) == 9 and rob.combinations()[0] == {"alpha": 1.0, "beta": 1.0}
    x, u = plant.x0, np.array([20.0, -2000.0])
    for combo, model in zip(rob.combinations(), models, strict=True):
        direct = create_plant("van_de_vusse", "dompc", **combo).discretize(None, "rk4", 2)
        np.testing.assert_array_equal(model.step(x, u), direct.step(x, u))
    assert not np.allclose(models[0].step(x, u), models[8].step(x, u))  # they differ
    np.testing.assert_array_equal(models[0].step(x, u), problem.model.step(x, u))


def test_scenario_models_keep_a_collocation_models_degree_and_scheme():
    plant = create_plant("van_de_vusse", "dompc")
    model = plant.discretize(None, "collocation", 1, degree=3, scheme="legendre")
    models = scenario_models(make_problem(plant, model=model), Robust.parse(TREE))
    assert all(m.choice == model.choice for m in models)
    x, u = plant.x0, np.array([20.0, -2000.0])
    direct = create_plant("van_de_vusse", "dompc", alpha=0.95, beta=0.9).discretize(
        None, "collocation", 1, degree=3, scheme="legendre")
    np.testing.assert_array_equal(models[8].step(x, u), direct.step(x, u))


@pytest.mark.parametrize("tree, n_scen, shared", [
    (TREE, 9, 1),  # robust horizon 1: u(0) shared, u(1) each scenario's own
    ({"parameters": {"alpha": [1.0, 0.95], "beta": [1.0, 1.1]}, "horizon": 2}, 16, 2),
])
def test_scenario_count_and_non_anticipativity(tree, n_scen, shared):
    plant, ctrl = _built(tree)
    ocp = ctrl.ocp
    assert ctrl.describe()["n_scenarios"] == n_scen
    M = n_scen ** (1 / shared)
    assert [nodes.size for nodes in ocp.z_nodes] == [round(M ** min(k, shared))
                                                    for k in range(ocp.N + 1)]
    step = ctrl.step(0, plant.x0.copy())
    assert step.info["source"] == "primary", step.info
    v = ctrl.chain.solution
    u0 = stage_inputs(ocp, v, 0)  # u(0) as every node of stage 1 holds it
    assert u0.shape == (round(M), 2)
    np.testing.assert_allclose(u0, u0[:1].repeat(len(u0), 0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(step.u, u0[0], rtol=0, atol=1e-9)  # the applied input
    def spread(u):  # the largest spread of one input over the rows, per input range
        return float(np.max(np.ptp(u, axis=0) / (plant.u_max - plant.u_min)))

    # after the robust horizon the scenarios' inputs are their own (they differ)
    assert spread(stage_inputs(ocp, v, shared)) > 1e-4
    if shared == 2:  # u(1): equal among the children of one stage-1 node, not across
        groups = stage_inputs(ocp, v, 1).reshape(4, 4, 2)
        np.testing.assert_allclose(groups, groups[:, :1].repeat(4, 1), rtol=0, atol=1e-9)
        assert spread(groups[:, 0]) > 1e-4, groups[:, 0]


def test_multistage_keeps_T_below_140_under_mismatch_where_nominal_does_not():
    """do-mpc's robustness case (true alpha = 0.95, beta = 1.1): the nominal NMPC's reactor
    temperature passes 140 C (about step 15-20), the multi-stage NMPC's stays below."""
    plant = create_plant("van_de_vusse", "dompc", duration=0.11)  # 22 steps, past the peak
    true = create_plant("van_de_vusse", "dompc", alpha=0.95, beta=1.1)
    model = plant.discretize(None, "rk4", 2)
    peak = {}
    for name, extra in (("nominal", {}), ("robust", {"robust": TREE})):
        loop = ClosedLoop(plant, create_controller("nmpc", {**PARAMS, **extra}), model=model)
        run = loop.run(0, true_plant=true)
        assert run.status == "ok", run.message
        assert all(i["source"] in ("primary", "ipopt_fallback") for i in run.info)
        peak[name] = float(run.x[:, 2].max())
    assert peak["nominal"] > 140.3, peak
    assert peak["robust"] <= 140.0 + 0.05, peak
    assert peak["robust"] > 139.0, peak  # it does not get there by running cold


@pytest.mark.parametrize("robust, match", [
    ("yes", "must be a table"),
    ({"parameters": {}}, "name at least one"),
    ({"parameters": {"alpha": []}}, "non-empty list"),
    ({"parameters": {"alpha": [1.0, "x"]}}, "non-empty list"),
    ({"parameters": {"alpha": [1.0]}, "horizon": 0}, "horizon = 0"),
    ({"parameters": {"alpha": [1.0]}, "horzon": 1}, "did you mean 'horizon'"),
    ({"parameters": {"alpha": [1.0]}, "solver": "fatrop"}, "use one of"),
])
def test_bad_robust_options_are_refused_by_the_config(robust, match):
    with pytest.raises(ConfigError, match=match):
        create_controller("nmpc", {"robust": robust})


@pytest.mark.parametrize("robust, match", [
    ({"parameters": {"alfa": [1.0, 0.95]}}, "no parameter 'alfa'.*did you mean 'alpha'"),
    ({"parameters": {"alpha": [1.0, 0.95]}, "horizon": 7}, "exceeds the prediction horizon"),
])
def test_bad_robust_options_are_refused_at_build(robust, match):
    with pytest.raises(ConfigError, match=match):
        _built(robust)


@pytest.mark.parametrize("robust, match", [
    ('{ parameters = { alfa = [1.0, 0.95] } }', "no parameter 'alfa'"),
    ('{ parameters = { alpha = [] } }', "non-empty list"),
    ('{ parameters = { alpha = [1.0, 0.95] }, horizon = 0 }', "horizon = 0"),
    ('{ parameters = { alpha = [1.0, 0.95] }, horizon = 4 }', "exceeds the prediction"),
])
def test_a_study_with_a_bad_robust_option_is_refused_at_load(tmp_path, capsys, robust, match):
    path = tmp_path / "bad.toml"
    path.write_text(textwrap.dedent(f"""
        [study]
        name = "bad"
        runs = 1
        [[variant]]
        label = "do-mpc CSTR"
        plant = "van_de_vusse"
        case = "dompc"
        [[controller]]
        label = "NMPC multi-stage"
        name = "nmpc"
        params = {{ horizon = 3, robust = {robust} }}
    """))
    assert_refused_at_load(path, tmp_path / "out", capsys, match)


def test_the_plan_states_of_a_tree_are_the_nominal_scenarios_path():
    plant, ctrl = _built(TREE)
    ctrl.step(0, plant.x0.copy())
    ocp, v = ctrl.ocp, ctrl.chain.solution
    n = plant.n
    nominal = np.array([ocp.z_offset[:n] + ocp.z_scale[:n] * v[int(nodes[0]): int(nodes[0]) + n]
                        for nodes in ocp.z_nodes])
    states = ctrl.chain.plan_states
    assert states.shape == (ocp.N + 1, n)
    np.testing.assert_array_equal(states, nominal)
    np.testing.assert_allclose(states[0], plant.x0, rtol=0, atol=1e-9)  # x(k) is the estimate
    # and the first predicted state is the nominal model's step from it with the applied input
    model = plant.discretize(None, "rk4", 2)
    np.testing.assert_allclose(states[1], model.step(plant.x0, ctrl.u_prev), rtol=1e-6)


def test_describe_says_what_runs_on_the_tree_and_the_slacks_keep_their_weights():
    plant, ctrl = _built(TREE)
    d = ctrl.describe()
    assert (d["solver_used"], d["qp_solver_used"], d["screening_used"]) == ("sqp", "qrqp", "off")
    assert d["hessian_used"] == "gauss-newton"
    soft = [c for c in plant.constraints if c.kind == "soft"]
    assert ctrl.ocp.slack_weights.size == len(soft) > 0
    np.testing.assert_array_equal(ctrl.ocp.slack_weights, PARAMS["constraint_weight"])


@pytest.mark.parametrize("extra, match", [
    ({"objective": {"stage": "-cB"}}, "tracking objective only"),
])
def test_an_objective_with_robust_is_refused_at_build(extra, match):
    plant = create_plant("van_de_vusse", "dompc")
    problem = make_problem(plant, model=plant.discretize(None, "rk4", 2))
    ctrl = create_controller("nmpc", {**PARAMS, "horizon": 6, "robust": TREE, **extra})
    with pytest.raises(ConfigError, match=match):
        ctrl.build(problem)


def test_a_terminal_constraint_with_robust_is_refused_at_build():
    plant = create_plant("van_de_vusse", "dompc",
                         constraints={"cB": {"min": 0.1, "terminal": True}})
    problem = make_problem(plant, model=plant.discretize(None, "rk4", 2))
    ctrl = create_controller("nmpc", {**PARAMS, "horizon": 6, "robust": TREE})
    with pytest.raises(ConfigError, match="no terminal constraints"):
        ctrl.build(problem)
