"""Custom objectives: the safe expression parser, NMPC with a stage and a terminal cost (on a
shipped plant and on plants of the tests only), the sampling controllers through the rollout
engine, the refusal where a controller cannot, and a variant's criteria."""

import casadi as ca
import numpy as np
import pytest
from bad_input_helpers import assert_refused_at_load
from plants_testonly import oscillator

import nmpcbench as nb
from nmpcbench.compute.rollout import TERMS, Rollout
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.expressions import parse, plant_symbols
from nmpcbench.core.metrics import criteria as criteria_of
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.objective import Objective, resolve
from nmpcbench.core.simulate import ClosedLoop, make_problem
from nmpcbench.plugins.registry import create_controller, create_plant


# ------------------------------------------------------------------------- the parser
def test_parse_builds_the_expression_over_the_symbols():
    x = ca.SX.sym("x", 2)
    e = parse("-a * b**2 + sqrt(max(a, 1)) / 2", {"a": x[0], "b": x[1]}, "t")
    f = ca.Function("f", [x], [e])
    assert float(f([3.0, 2.0])) == pytest.approx(-3 * 4 + np.sqrt(3) / 2, rel=1e-14)


@pytest.mark.parametrize("text, match", [
    ("a + c", "unknown symbol 'c'"),
    ("__import__('os').system('true')", "not allowed"),
    ("__import__('os')", "unknown function '__import__'"),
    ("a.real", "not allowed"),
    ("a[0]", "not allowed"),
    ("a if a else 1", "not allowed"),
    ("open('f')", "unknown function 'open'"),
    ("a +", "not a valid expression"),
    ("'text'", "not allowed"),
])
def test_parse_refuses_everything_outside_the_whitelist(text, match):
    with pytest.raises(ConfigError, match=match):
        parse(text, {"a": ca.SX.sym("a")}, "where")


def test_symbols_of_a_plant_name_states_inputs_outputs_moves_references_parameters():
    plant = create_plant("van_de_vusse", None, "gaussian")
    x, u, du = ca.SX.sym("x", 4), ca.SX.sym("u", 2), ca.SX.sym("du", 2)
    r = ca.SX.sym("r", 2)
    table = plant_symbols(plant, x, u, du, r)
    for name in ("cA", "cB", "T", "TK", "F_V", "Q_K", "du_F_V", "r_cB", "r_T", "cB_meas", "k10"):
        assert name in table, name
    assert table["k10"] == pytest.approx(plant.params["k10"])


# ------------------------------------------------------------------------- NMPC
def _first_plan(plant, params):
    ctrl = create_controller("nmpc", {"estimator": "true", **params})
    ClosedLoop(plant, ctrl)  # builds the controller
    ctrl.reset(np.random.default_rng(0))
    ctrl.step(0, plant.x0)  # the true-state estimator reads the state
    return ctrl


def test_economic_objective_raises_the_production_of_b():
    """van_de_vusse's `economic` objective maximizes F/V cB: against tracking (cB = 1.0) the
    plan runs a higher flow, and the closed loop produces more B."""
    plant = create_plant("van_de_vusse", None, "gaussian", duration=0.1)
    runs = {}
    for obj in ("tracking", "economic"):
        ctrl = create_controller("nmpc", {"estimator": "true", "objective": obj})
        runs[obj] = (ClosedLoop(plant, ctrl).run(seed=0), ctrl)
    prod = {k: float(np.mean(r.u[:, 0] * r.x[1:, 1])) for k, (r, _) in runs.items()}
    assert runs["economic"][0].status == "ok"
    assert np.mean(runs["economic"][0].u[:, 0]) > np.mean(runs["tracking"][0].u[:, 0]) + 5
    assert prod["economic"] > 1.2 * prod["tracking"]
    d = runs["economic"][1].describe()
    assert d["hessian_used"] == "exact" and "not a sum of squares" in d["hessian_note"]
    assert d["objective_used"]["name"] == "economic"
    assert "hessian_used" not in runs["tracking"][1].describe()


def test_tracking_written_as_an_expression_gives_the_tracking_plan():
    """The standard cost written out by hand, q ((r - p) / band)^2 + r (du / range)^2, is the
    same problem: the same plan (exact Hessian against Gauss-Newton, to the tolerance)."""
    plant = oscillator()
    band, width = plant.success_band[0], float(plant.u_max[0] - plant.u_min[0])
    ref = _first_plan(plant, {"horizon": 15, "q": 1e-5})  # small q: an unsaturated plan
    text = f"1e-5 * ((r_p - p) / {band})**2"
    own = _first_plan(plant, {"horizon": 15, "objective": {"stage": text}})
    assert own.describe()["hessian_used"] == "exact"
    assert np.sum(np.abs(ref.chain.plan) < 0.9 * plant.u_max[0]) == 15  # unsaturated
    np.testing.assert_allclose(own.chain.plan, ref.chain.plan, atol=1e-5 * width)
    # and a different stage cost makes a different plan (the comparison can fail)
    other = _first_plan(plant, {"horizon": 15, "objective": {"stage": f"10 * {text}"}})
    assert np.max(np.abs(other.chain.plan - ref.chain.plan)) > 1e-2


def test_terminal_cost_pulls_the_end_of_the_plan():
    """Only a terminal cost (x_N - 0.1)^2 on the oscillator: the plan ends at p = 0.1."""
    plant = oscillator()
    ctrl = _first_plan(plant, {"horizon": 20, "r": 1e-4,
                               "objective": {"terminal": "1e4 * ((p - 0.1)**2 + v**2)"}})
    end = ctrl.chain.plan_states[-1]
    assert end[0] == pytest.approx(0.1, abs=2e-3) and abs(end[1]) < 2e-2
    assert abs(ctrl.chain.plan_states[5][0] - 0.1) > 0.1  # only the end is pulled


def test_callable_objective_from_python():
    plant = oscillator()
    obj = Objective(stage=lambda x, u, du, r, p: 1e3 * (x[0] - r[0]) ** 2, name="py")
    ctrl = _first_plan(plant, {"horizon": 10, "objective": obj})
    assert ctrl.describe()["objective_used"]["name"] == "py"
    assert ctrl.chain.plan[0, 0] > 1.0  # pushes towards the set point at full force


@pytest.mark.parametrize("spec, match", [
    ({"stage": "p + q"}, "unknown symbol 'q'"),
    ({"terminal": "u**2"}, "terminal cost is on the final state only"),
    ({"stage": "p", "weight": 2}, "unknown keys"),
    ("economic", "names the objectives"),
    ({"stage": 3}, "as a string"),
])
def test_bad_objectives_are_refused(spec, match):
    with pytest.raises(ConfigError, match=match):
        resolve(oscillator(), spec, "nmpc")


# ------------------------------------------------------------------------- rollout engine
def test_rollout_objective_replaces_the_tracking_term():
    """The engine's tracking term with an objective is the stage cost summed along the
    predicted trajectory plus the terminal cost (checked against the model stepped by hand)."""
    plant = oscillator()
    model = plant.discretize()
    obj = Objective(stage="p**2 + 0.5 * u * du_u", terminal="3 * v**2")
    ro = Rollout(model, 4, 3, objective=obj, path="interpreted")
    rng = np.random.default_rng(1)
    x0, U = rng.normal(size=(3, 2)), rng.normal(size=(3, 4, 1))
    out = ro(x0=x0, U=U, u_prev=np.array([0.2]))
    for j in range(3):
        x, u_last, want = x0[j], 0.2, 0.0
        for i in range(4):
            u = U[j, i, 0]
            x = model.step(x, np.array([u]))
            want += x[0] ** 2 + 0.5 * u * (u - u_last)
            u_last = u
        want += 3 * x[1] ** 2
        assert out["terms"][j, TERMS.index("tracking")] == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize("name", ["mppi", "pfmpc"])
def test_sampling_controllers_take_the_economic_objective(name):
    plant = create_plant("van_de_vusse", None, "gaussian", duration=0.1)
    flows = {}
    for obj in ("tracking", "economic"):
        ctrl = create_controller(name, {"estimator": "true", "objective": obj})
        run = ClosedLoop(plant, ctrl).run(seed=0)
        assert run.status == "ok"
        flows[obj] = float(np.mean(run.u[:, 0]))
    assert flows["economic"] > flows["tracking"] + 5


def test_cacc_refuses_an_objective_in_one_line():
    with pytest.raises(ConfigError, match="cacc: objective = 'economic' is not supported"):
        create_controller("cacc", {"objective": "economic"})


# ------------------------------------------------------------------------- study files
STUDY = """
[study]
name = "obj"
runs = 1
[[variant]]
plant = "van_de_vusse"
duration = 0.05
{variant_extra}
[[controller]]
label = "NMPC"
name = "nmpc"
estimator = "true"
{controller_extra}
"""


def _study(tmp_path, name, variant_extra="", controller_extra=""):
    path = tmp_path / f"{name}.toml"
    path.write_text(STUDY.format(variant_extra=variant_extra, controller_extra=controller_extra))
    return path


def test_a_study_selects_an_objective_and_the_criteria(tmp_path):
    path = _study(tmp_path, "ok", 'criteria = ["cB"]', 'objective = "economic"')
    study = nb.load_study(path)
    assert study.controllers[0].params["objective"] == "economic"
    plant = create_plant("van_de_vusse", None, "gaussian", **study.variants[0].overrides)
    assert plant.criteria == ("cB",)
    ctrl = create_controller("nmpc", study.controllers[0].params)
    run = ClosedLoop(plant, ctrl).run(seed=0)
    assert run.meta["criteria"] == ["cB"]
    m = evaluate(run)
    e = (run.r - run.x[:, [1, 2]]) * np.asarray(run.plant.report_scale)
    dt = float(run.t[1] - run.t[0])
    assert m["ISE"] == pytest.approx(criteria_of(e[:, :1], run.t, dt)["ISE"], rel=1e-12)
    assert m["ISE"] != pytest.approx(criteria_of(e, run.t, dt)["ISE"], rel=1e-3)


@pytest.mark.parametrize("controller_extra, variant_extra, match", [
    ('objective = { stage = "-F_V * cBx" }', "", "unknown symbol 'cBx'"),
    ('objective = "profit"', "", "names the objectives"),
    ("", 'criteria = ["cA"]', "criteria"),
])
def test_bad_objectives_in_a_study_are_refused_at_load(tmp_path, capsys, controller_extra,
                                                       variant_extra, match):
    path = _study(tmp_path, "bad", variant_extra, controller_extra)
    assert_refused_at_load(path, tmp_path / "out", capsys, match)


def test_cacc_with_an_objective_is_refused_at_load(tmp_path, capsys):
    path = _study(tmp_path, "bad")
    path.write_text(path.read_text().replace('name = "nmpc"\nestimator = "true"',
                                             'name = "cacc"\nobjective = "economic"'))
    assert_refused_at_load(path, tmp_path / "out", capsys, "not supported")


def test_make_problem_is_unchanged_by_an_objective():
    """The objective is the controller's: the problem (reference, controlled states) stays."""
    plant = create_plant("van_de_vusse", None, "gaussian")
    assert make_problem(plant).controlled == (1, 2)


def test_a_controller_without_the_option_is_refused_at_load(tmp_path, capsys):
    path = _study(tmp_path, "bad")
    path.write_text(path.read_text().replace('name = "nmpc"\nestimator = "true"',
                                             'name = "pid"\nobjective = "economic"'))
    assert_refused_at_load(path, tmp_path / "out", capsys, "has a fixed cost")
