"""Every controller's and estimator's Config refuses out-of-range and non-finite values where
they enter, with a message naming the controller, the key and the fix; what needs the plant
(a horizon cap from a memory estimate) is refused at build, before anything large is built."""

import math
import time

import pytest

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import make_problem
from nmpcbench.plugins.registry import create_controller, create_estimator

NAN, INF = math.nan, math.inf

CONTROLLER_CASES = [
    ("nmpc", {"horizon": 0}, "nmpc: horizon = 0 must be an integer >= 1; give the prediction "
                             "horizon in steps"),
    ("nmpc", {"q": -1.0}, r"nmpc: q = -1.0 must be finite and >= 0; give a unit-free weight"),
    ("nmpc", {"q": NAN}, "nmpc: q = nan must be finite and >= 0"),
    ("nmpc", {"r": [1.0, INF]}, r"nmpc: r = \[1.0, inf\] must be finite"),
    ("nmpc", {"tol": 0.0}, "nmpc: tol = 0.0 must be finite and > 0"),
    ("nmpc", {"max_iter": 0}, "nmpc: max_iter = 0 must be an integer >= 1"),
    ("nmpc", {"bound_margin": 0.5}, r"nmpc: bound_margin = 0.5 must be in \[0, 0.5\)"),
    ("nmpc", {"du_max": 0.0}, "nmpc: du_max = 0.0 must be finite and > 0"),
    ("nmpc", {"box_weight": -1.0}, "nmpc: box_weight"),
    ("mppi", {"samples": -3}, "mppi: samples = -3 must be an integer >= 2"),
    ("mppi", {"horizon": 0}, "mppi: horizon = 0 must be an integer >= 1"),
    ("mppi", {"temperature": 0.0}, "mppi: temperature = 0.0 must be finite and > 0"),
    ("mppi", {"temperature_abs": -1.0}, "mppi: temperature_abs"),
    ("mppi", {"sigma": -0.1}, "mppi: sigma"),
    ("mppi", {"correlation": 1.0}, r"mppi: correlation = 1.0 must be in \[0, 1\)"),
    ("mppi", {"iterations": 0}, "mppi: iterations = 0 must be an integer >= 1"),
    ("mppi", {"effort": NAN}, "mppi: effort = nan"),
    ("pfmpc", {"particles": 1}, "pfmpc: particles = 1 must be an integer >= 2"),
    ("pfmpc", {"tau": 0.0}, "pfmpc: tau = 0.0 must be finite and > 0"),
    ("pfmpc", {"resample_threshold": 1.5}, r"pfmpc: resample_threshold = 1.5 must be in \[0, 1\]"),
    ("pfmpc", {"sigma_v": -0.01}, "pfmpc: sigma_v"),
    ("pfmpc", {"horizon": 0}, "pfmpc: horizon"),
    ("pid", {"kp": NAN}, "pid: kp = nan must be a finite number"),
    ("pid", {"tau_d": -1.0}, "pid: tau_d = -1.0 must be finite and >= 0"),
    ("pid", {"gain_scale": INF}, "pid: gain_scale"),
    ("lqr", {"r": 0.0}, r"lqr: r = 0.0 must be finite and > 0; .*dlqr needs R > 0"),
    ("lqr", {"q": -1.0}, "lqr: q = -1.0"),
    ("lqr", {"q_other": NAN}, "lqr: q_other"),
    ("cacc", {"N": 0}, "cacc: N = 0 must be an integer >= 1; give the number of ants"),
    ("cacc", {"T_p": 0}, "cacc: T_p = 0 must be an integer >= 1"),
    ("cacc", {"l_max": 0}, "cacc: l_max = 0"),
    ("cacc", {"N_t": 0}, "cacc: N_t = 0"),
    ("cacc", {"w_TE": -1.0}, "cacc: w_TE = -1.0 must be finite and >= 0; give the tracking"),
    ("cacc", {"w_prior": NAN}, "cacc: w_prior = nan"),
    ("cacc", {"sigma_v": INF}, "cacc: sigma_v = inf"),
    ("cacc", {"sigma_floor": -0.1}, "cacc: sigma_floor"),
]

ESTIMATOR_CASES = [
    ("pf", {"n_particles": 1}, "pf: n_particles = 1 must be an integer >= 2"),
    ("pf", {"resample_threshold": 0.0}, r"pf: resample_threshold = 0.0 must be in \(0, 1\]"),
    ("pf", {"roughening": -0.5}, "pf: roughening = -0.5 must be finite and >= 0"),
    ("ekf", {"r_scale": 0.0}, "ekf: r_scale = 0.0 must be finite and > 0"),
    ("ekf", {"q_scale": NAN}, "ekf: q_scale = nan"),
    ("ekf", {"q_floor": -1.0}, "ekf: q_floor"),
    ("ukf", {"alpha": 0.0}, "ukf: alpha = 0.0 must be finite and > 0"),
    ("ukf", {"kappa": INF}, "ukf: kappa = inf must be a finite number"),
    ("ukf", {"beta": -1.0}, "ukf: beta"),
]


def _non_finite(params):
    return any(isinstance(v, float) and not math.isfinite(v) for v in
               (x for p in params.values() for x in (p if isinstance(p, list) else [p])))


@pytest.mark.parametrize(("name", "params", "match"), CONTROLLER_CASES)
def test_controller_config_ranges(name, params, match):
    """Directly in Python, the Config itself refuses the value with its own message; through
    the parameter path (TOML, --set) a non-finite number is refused where it enters."""
    from nmpcbench.plugins.registry import controller_class

    cls = controller_class(name).Config
    coerced = {k: tuple(v) if isinstance(v, list) else v for k, v in params.items()}
    with pytest.raises(ConfigError, match=match) as err:
        cls(**coerced)
    assert ";" in str(err.value)  # the message goes on with the fix
    via = (rf"controller '{name}': \w+ = (nan|inf) must be a finite number" if
           _non_finite(params) else match)
    with pytest.raises(ConfigError, match=via):
        create_controller(name, params)


@pytest.mark.parametrize(("name", "params", "match"), ESTIMATOR_CASES)
def test_estimator_config_ranges(name, params, match):
    from nmpcbench.plugins.registry import estimator_class

    with pytest.raises(ConfigError, match=match):
        estimator_class(name).Config(**params)
    via = (rf"estimator '{name}': \w+ = (nan|inf) must be a finite number" if
           _non_finite(params) else match)
    with pytest.raises(ConfigError, match=via):
        create_estimator(name, params)


@pytest.mark.parametrize(("name", "params"), [("nmpc", {"estimator_params": {"n_particles": 0}}),
                                              ("pid", {"estimator": "pf", "estimator_params":
                                                       {"n_particles": 0}})])
def test_an_explicit_estimators_parameters_are_checked_with_the_controller(name, params):
    params = {"estimator": "pf", **params}
    with pytest.raises(ConfigError, match="pf: n_particles = 0"):
        create_controller(name, params)


def test_configs_are_checked_from_python_too():
    cls = type(create_controller("nmpc")).Config
    with pytest.raises(ConfigError, match="nmpc: horizon = -2"):
        cls(horizon=-2)
    with pytest.raises(ConfigError, match="nmpc: solver = 'fast'"):
        cls(solver="fast")


@pytest.mark.parametrize(("name", "key"), [("nmpc", "horizon"), ("mppi", "horizon"),
                                           ("pfmpc", "horizon"), ("cacc", "T_p")])
def test_a_horizon_past_the_memory_cap_is_refused_at_build(cstr, name, key):
    ctrl = create_controller(name, {key: 100_000})
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=rf"{name}: {key} = 100000 would build .* GB .* give a "
                                          r"horizon of at most \d+ steps"):
        ctrl.build(make_problem(cstr))
    assert time.perf_counter() - t0 < 2.0  # refused before building anything large


def test_the_cap_is_generous_for_ordinary_horizons(cstr):
    from nmpcbench.controllers.limits import BUILD_MEMORY_BUDGET, check_horizon

    problem = make_problem(cstr)
    check_horizon("nmpc", "horizon", 500, problem, bytes_per_instruction=1_000)
    with pytest.raises(ConfigError):
        check_horizon("nmpc", "horizon", BUILD_MEMORY_BUDGET, problem, bytes_per_instruction=1)


def test_plant_dependent_checks_happen_at_build(quad1):
    with pytest.raises(ConfigError, match="ukf: kappa = -7.0 must be > -n = -6"):
        create_estimator("ukf", {"kappa": -7.0}).build(make_problem(quad1))
    with pytest.raises(ConfigError, match="has no stabilizer"):
        from nmpcbench.plugins.registry import create_plant

        create_controller("mppi", {"stabilizer": True}).build(
            make_problem(create_plant("cstr", "6.5min")))


def test_table_defaults_on_a_plant_without_a_row_name_what_to_set():
    """On the README's tank (no row in the paper's tables) the defaults come from the plant;
    asking for a table explicitly names the parameters to set."""
    from plant_helpers import readme_tank

    problem = make_problem(readme_tank())
    with pytest.raises(ConfigError, match=r"pid: gains = 'paper' has no row for plant tank .*"
                                          r"set kp, ki and kd"):
        create_controller("pid", {"gains": "paper"}).build(problem)
    for name in ("pid", "cacc"):
        create_controller(name).build(problem)
    create_controller("pid", {"kp": 1.0, "ki": 0.5, "kd": 0.0}).build(problem)
