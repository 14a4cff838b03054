"""Every named check of a plant's, a constraint's and a study's constraint overrides'
validation refuses its bad input with its own message, and normalizes what it accepts."""

import math

import casadi as ca
import numpy as np
import pytest

import nmpcbench as nb
from nmpcbench.core.constraint_overrides import overridden
from nmpcbench.core.constraints import Constraint
from nmpcbench.core.errors import ConfigError


def _plant(**over) -> nb.Plant:
    """A one-state plant ``dx/dt = -x + u`` with everything valid unless ``over`` says."""
    xs, us = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    x = nb.Signal("x", "m")
    args = dict(name="t", case="c", problem_id="t", description="", states=(x,),
                inputs=(nb.Signal("u", "m/s"),), outputs=(x,),
                f=ca.Function("f", [xs, us], [-xs + us]), h=ca.Function("h", [xs], [xs]),
                G=np.ones((1, 1)), process_noise=nb.NoiseModel("gaussian", (0.01,)),
                measurement_noise=nb.NoiseModel("gaussian", (0.01,)), u_min=[0.0],
                u_max=[1.0], x_min=[-1.0], x_max=[2.0], dt=0.1, duration=1.0, x0=[0.0],
                u0=[0.0], x_hat0=[0.0], P0=[0.1], time_unit="s",
                reference=nb.Reference.constant((0,), 1.0))
    args.update(over)
    return nb.Plant(**args)


# ----------------------------------------------------------------------------- Plant
@pytest.mark.parametrize("over,match", [
    ({"measurement_noise": nb.NoiseModel("gaussian", (0.01, 0.01))},
     r"plant t: measurement noise needs 1 components"),
    ({"u_max": [1.0, 2.0]}, r"t\.u_max has 2 entries but needs 1; give a length-1 list"),
    ({"x_hat0": [math.inf]}, r"t\.x_hat0 = \[inf\] contains NaN or inf"),
    ({"P0": [[0.1, 0.0]]}, r"t\.P0 must be a symmetric PSD 1x1 matrix or diagonal"),
    ({"P0": [-0.1]}, r"t\.P0 must be a symmetric PSD"),
    ({"u_min": [2.0]}, r"t: u_min > u_max at index \[0\]; bounds cross, swap them"),
    ({"x_min": [3.0]}, r"t: x_min > x_max at index \[0\]"),
    ({"dt": 0.0}, r"t: dt = 0.0 must be a positive number"),
    ({"dt": math.nan}, r"t: dt = nan must be a positive number"),
    ({"duration": 0.05}, r"t: duration = 0.05 must be >= dt = 0.1"),
    ({"x0": [1.5], "x_max": [1.2], "reference": nb.Reference.constant((0,), 1.0)},
     r"t: x0 = \[1.5\] lies outside the plausible state box"),
    ({"x_hat0": [-1.5]}, r"t: x_hat0 = \[-1.5\] lies outside the plausible state box"),
    ({"reference": nb.Reference.constant((1,), 1.0)}, r"t: reference indices must lie in 0..0"),
    ({"success_band": (-0.1,)}, r"t: success_band \(-0.1,\) must be positive"),
    ({"preview": 1.5}, r"t: preview = 1.5 must be a whole number of samples >= 0"),
    ({"preview": -1}, r"t: preview = -1 must be a whole number"),
    ({"preview": True}, r"t: preview = True must be a whole number"),
    ({"preview": math.inf}, r"t: preview = inf must be a whole number"),
    ({"preview": "3"}, r"t: preview = '3' must be a whole number"),
    ({"true_method": "rk45"}, r"t: true_method = 'rk45' is unknown; use one of \['euler', "
                              r"'rk4', 'collocation'\]"),
    ({"true_substeps": 0}, r"t: true_substeps = 0 must be a whole number >= 1"),
    ({"true_substeps": 1.5}, r"t: true_substeps = 1.5 must be a whole number >= 1"),
    ({"true_substeps": "2"}, r"t: true_substeps = '2' must be a whole number >= 1"),
    ({"constraints": ("x <= 1",)}, r"plant t: constraints must be nmpcbench\.core\.constraints"
                                   r"\.Constraint objects"),
    ({"objectives": {"eco": 1.0}}, r"t: objectives must map names to"),
    ({"criteria": ("y",)}, r"t: criteria = \['y'\]: name some of the controlled states \['x'\]"),
    ({"criteria": ("x", "x")}, r"t: criteria = \['x', 'x'\]: .*each once"),
    ({"criteria": ()}, r"t: criteria = \[\]: name some"),
])
def test_each_plant_check_refuses_its_input(over, match):
    with pytest.raises(ConfigError, match=match):
        _plant(**over)


def test_plant_checks_normalize_what_they_accept():
    p = _plant(G=[0.5], P0=[[0.2]], success_band=(), preview=3.0, criteria="x",
               u_min=0.0)
    assert p.G.shape == (1, 1) and not p.G.flags.writeable  # a 1-state row, read-only
    assert p.P0.tolist() == [[0.2]] and not p.P0.flags.writeable
    assert p.success_band == (math.inf,)  # none given: any error is a success
    assert p.preview == 3 and isinstance(p.preview, int)
    assert p.criteria == ("x",)
    assert p.u_min.tolist() == [0.0] and not p.u_min.flags.writeable  # a scalar broadcast
    assert _plant(P0=[0.3]).P0.tolist() == [[0.3]]  # a diagonal
    assert _plant(success_band=(0.2,)).success_band == (0.2,)
    assert _plant().preview is None


def test_nu_and_ny_name_the_input_and_output_sizes():
    p = nb.create_plant("van_de_vusse")
    assert (p.nu, p.ny) == (2, 2)
    with pytest.warns(DeprecationWarning, match=r"Plant\.s is the older name of \.nu"):
        assert p.s == 2
    with pytest.warns(DeprecationWarning, match=r"DiscreteModel\.m is the older name of \.ny"):
        assert p.discretize().m == 2
    model = p.discretize()
    assert (model.nu, model.ny) == (2, 2)


# ----------------------------------------------------------------------------- Constraint
@pytest.mark.parametrize("kwargs,match", [
    ({"kind": "firm"}, r"constraint on 'x': kind 'firm' must be 'hard' or 'soft'"),
    ({"on": "input"}, r"constraint on 'x': on = 'input' must be 'state' or 'output'"),
    ({"lower": 2.0, "upper": 1.0}, r"need lower < upper \(infinite on a free side\), got "
                                   r"\[2.0, 1.0\]"),
    ({"lower": 1.0, "upper": 1.0}, r"need lower < upper"),
    ({"lower": math.nan}, r"need lower < upper"),
    ({"lower": math.inf}, r"need lower < upper"),
    ({"upper": -math.inf, "lower": -math.inf}, r"need lower < upper"),
    ({"lower": -math.inf, "upper": math.inf}, r"both bounds are infinite; give at least one"),
    ({"scale": 0.0}, r"constraint on 'x': scale = 0.0 must be a positive number"),
    ({"scale": math.inf}, r"scale = inf must be a positive number"),
    ({"weight": -1.0}, r"constraint on 'x': weight = -1.0 must be a positive number \(the L1"),
    ({"weight": True}, r"weight = True must be a positive number"),
    ({"weight": "1"}, r"weight = '1' must be a positive number"),
    ({"expr": "x + 1"}, r"constraint on 'x': an expression constraint needs expr \(text\), and "
                        r"only it"),
    ({"on": "expression"}, r"an expression constraint needs expr"),
    ({"terminal": 1}, r"constraint on 'x': terminal = 1 must be true or false"),
])
def test_each_constraint_check_refuses_its_input(kwargs, match):
    args = {"lower": 0.0, "upper": 1.0, **kwargs}
    with pytest.raises(ConfigError, match=match):
        Constraint("x", **args)


def test_constraint_checks_store_float_bounds():
    c = Constraint("x", lower=0, upper=1, weight=2, scale=0.5)
    assert (type(c.lower), type(c.upper), c.lower, c.upper) == (float, float, 0.0, 1.0)
    assert Constraint("x", upper=1).lower == -math.inf


# ----------------------------------------------------------------------------- overrides
@pytest.mark.parametrize("spec,match", [
    ("none", r"constraints = 'none': give a table of signal -> \{ min, max, kind \} or 'none'"),
    ({"F/V": {"max": 1.0, "terminal": True}},
     r"constraints\.F/V: a terminal constraint on the input 'F/V'; terminal constraints are "
     r"on the final state"),
    ({"F/V": {"max": 1.0}}, r"constraints\.F/V: plant van_de_vusse has no state or output "
                            r"'F/V'; its states are \['cA', 'cB', 'T', 'TK'\], its outputs "
                            r"\['cB_meas', 'T_meas'\]$"),
    ({"T": {}}, r"constraints\.T = \{\}: give a table with some of \['min', 'max', 'kind', "
                r"'on', 'scale', 'weight', 'terminal'\], or 'none'"),
    ({"T": 140.0}, r"constraints\.T = 140.0: give a table with some of"),
    ({"T": {"maximum": 1.0}}, r"constraints\.T: unknown keys \['maximum'\]; use \['min'"),
    ({"cB": {"min": 0.1, "terminal": "yes"}},
     r"constraints\.cB\.terminal = 'yes': write true or false"),
    ({"T": {"weight": 0}}, r"constraints\.T\.weight = 0: give a positive number \(the L1 "
                           r"penalty per scale and step\)"),
    ({"T": {"weight": True}}, r"constraints\.T\.weight = True: give a positive number"),
    ({"T": {"weight": "5"}}, r"constraints\.T\.weight = '5': give a positive number"),
    ({"T": {"min": "60"}}, r"constraints\.T\.min = '60': give a number in the signal's unit"),
    ({"T": {"scale": False}}, r"constraints\.T\.scale = False: give a number in the signal's"),
])
def test_each_override_check_refuses_its_input(spec, match):
    with pytest.raises(ConfigError, match=match):
        overridden(nb.create_plant("van_de_vusse"), spec)


def test_an_override_names_an_expression_constraint():
    plant = _plant(outputs=(nb.Signal("y", "m"),),
                   constraints=(Constraint("g", upper=1.0, on="expression", expr="x + u"),))
    with pytest.raises(ConfigError, match=r"has no state or output 'q'; its states are \['x'\], "
                                          r"its outputs \['y'\], its expression constraints "
                                          r"\['g'\]"):
        overridden(plant, {"q": {"max": 1.0}})
    (g,) = overridden(plant, {"g": {"max": 0.5}})
    assert (g.upper, g.on, g.expr) == (0.5, "expression", "x + u")


def test_override_changes_a_matching_constraint_or_adds_one():
    plant = nb.create_plant("van_de_vusse")
    out = overridden(plant, {"T": {"max": 130, "kind": "soft", "weight": 7}})
    changed = [c for c in out if c.signal == "T" and c.kind == "soft"]
    assert len(out) == len(plant.constraints) and len(changed) == 1
    soft = changed[0]
    assert (soft.lower, soft.upper, soft.weight) == (100.0, 130.0, 7.0)
    assert soft.scale is None  # the bounds moved: the plant resolves the scale anew
    assert soft.reason.endswith("(changed by the study)")
    # without a kind the first constraint on the signal changes (the hard one), scale kept
    first = overridden(plant, {"T": {"scale": 5}})[0]
    assert (first.kind, first.scale, first.upper) == ("hard", 5.0, 140.0)
    # a terminal table adds a terminal constraint beside the path ones, in the state's unit
    term = overridden(plant, {"cB": {"min": 0.8, "terminal": True}})[-1]
    assert (term.signal, term.on, term.unit, term.terminal, term.lower) == (
        "cB", "state", plant.states[1].unit, True, 0.8)
    assert term.reason == "set by the study"
    # an output gets on = "output" and the output's unit
    out_c = overridden(plant, {"T_meas": {"max": 130.0}})[-1]
    assert (out_c.on, out_c.unit) == ("output", plant.outputs[1].unit)
    assert all(c.signal != "T" for c in overridden(plant, {"T": "none"}))


def test_an_added_constraint_needs_a_signal_of_its_kind():
    # an output named with on = "state", or a path constraint added on an expression's name
    with pytest.raises(ConfigError, match=r"constraints\.T_meas: no constraint on it to change "
                                          r"and no state of that name to add one on"):
        overridden(nb.create_plant("van_de_vusse"), {"T_meas": {"max": 1.0, "on": "state"}})
    plant = _plant(outputs=(nb.Signal("y", "m"),),
                   constraints=(Constraint("g", upper=1.0, on="expression", expr="x + u"),))
    with pytest.raises(ConfigError, match=r"constraints\.g: no constraint on it to change and "
                                          r"no output of that name"):
        overridden(plant, {"g": {"max": 0.5, "terminal": True}})
    with pytest.raises(ConfigError, match=r"on = 'input' must be 'state' or 'output'"):
        overridden(nb.create_plant("van_de_vusse"), {"T_meas": {"max": 1.0, "on": "input"}})
