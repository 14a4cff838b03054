"""Bad input gets an error naming the input and the fix."""

import numpy as np
import pytest

from nmpcbench.cli import main
from nmpcbench.core.errors import ConfigError, MeasurementError
from nmpcbench.core.simulate import make_problem, simulate
from nmpcbench.plugins.registry import create_controller, create_estimator, create_plant


def test_unknown_plant_suggests_a_name():
    with pytest.raises(ConfigError, match=r"unknown plant 'cstrr'.*did you mean 'cstr'"):
        create_plant("cstrr")


def test_unknown_controller_and_estimator():
    with pytest.raises(ConfigError, match="unknown controller 'pdi'.*available"):
        create_controller("pdi")
    with pytest.raises(ConfigError, match="unknown estimator"):
        create_estimator("kalman9")


def test_unknown_case_and_noise():
    with pytest.raises(ConfigError, match="no case 'case3'.*case1"):
        create_plant("quadrotor", "case3")
    with pytest.raises(ConfigError, match="noise 'laplace'"):
        create_plant("cstr", noise="laplace")


def test_unknown_parameter_lists_valid_ones():
    with pytest.raises(ConfigError, match=r"kpp: unknown parameter.*did you mean 'kp'"):
        create_controller("pid", {"kpp": 1.0})
    with pytest.raises(ConfigError, match="must be a number"):
        create_controller("pid", {"kp": "big"})
    with pytest.raises(ConfigError, match="must be one of"):
        create_controller("pid", {"derivative": "future"})
    with pytest.raises(ConfigError, match="sigma: unknown parameter"):
        create_plant("cstr", sigma=1.0)


@pytest.mark.parametrize("key,value,match", [
    ("x0", [0.1], "x0 has 1 entries but needs 2"),
    ("u0", [1.0, 2.0], "u0 has 2 entries but needs 1"),
    ("x0", [0.1, 700.0], "outside the plausible state box"),
    ("x0", [np.nan, 440.0], "NaN"),
])
def test_wrong_initial_values(key, value, match):
    with pytest.raises(ConfigError, match=match):
        create_plant("cstr", **{key: value})


def test_crossing_bounds():
    with pytest.raises(ConfigError, match="u_min > u_max.*swap"):
        create_plant("cstr", u_min=[130.0], u0=[125.0])


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan")])
def test_non_positive_dt(dt, cstr):
    with pytest.raises(ConfigError, match="dt"):
        create_plant("cstr", dt=dt)
    with pytest.raises(ConfigError, match="dt"):
        cstr.discretize(dt)


def test_bad_discretization_method(cstr):
    with pytest.raises(ConfigError, match="method 'heun'"):
        cstr.discretize(method="heun")
    with pytest.raises(ConfigError, match="substeps"):
        cstr.discretize(substeps=0)


def test_duration_shorter_than_a_step(cstr):
    with pytest.raises(ConfigError, match="duration"):
        simulate(cstr, create_controller("pid"), duration=0.01)


def test_nan_measurement_names_the_fix(cstr):
    ctrl = create_controller("pid")
    ctrl.build(make_problem(cstr))
    ctrl.reset(np.random.default_rng(0))
    with pytest.raises(MeasurementError, match="NaN.*hold the last valid"):
        ctrl.step(0, np.array([np.nan]))
    with pytest.raises(MeasurementError, match="2 entries, expected 1"):
        ctrl.step(0, np.array([449.0, 0.1]))


def test_pid_needs_one_input_per_controlled_state(cstr):
    with pytest.raises(ConfigError, match="kp needs 1 or 1"):
        ctrl = create_controller("pid", {"kp": [1.0, 2.0]})
        ctrl.build(make_problem(cstr))


def test_cli_reports_errors_with_exit_code_2(capsys):
    assert main(["simulate", "--plant", "nope", "--controller", "pid"]) == 2
    assert "unknown plant 'nope'" in capsys.readouterr().err
    assert main(["simulate", "--plant", "cstr", "--controller", "pid", "--set", "kp"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err


@pytest.mark.parametrize("name, params", [("nmpc", {"solver": "sqp"}), ("pid", {}),
                                          ("hold", {}), ("mppi", {}), ("lqr", {}),
                                          ("pfmpc", {}), ("cacc", {"variant": "robust"})])
def test_an_initial_input_outside_the_bounds_is_history(name, params):
    """u0 = 0 l/min below the CSTR's 80 l/min bound (do-mpc's examples start so): every
    controller runs, and every applied input lies inside the bounds."""
    from nmpcbench.core.simulate import simulate
    from nmpcbench.plugins.registry import create_controller

    plant = create_plant("cstr", "6.5min", u0=[0.0], duration=0.5)
    run = simulate(plant, create_controller(name, params), seed=10_000)
    assert run.status == "ok"
    assert np.all(run.u >= plant.u_min - 1e-12) and np.all(run.u <= plant.u_max + 1e-12)
