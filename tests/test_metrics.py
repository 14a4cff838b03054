import numpy as np
import pytest

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import criteria, effort, rmse, smoothness, timing


def test_constant_error_closed_form():
    K, dt, c = 20, 0.5, -0.3
    t = np.arange(K + 1) * dt
    e = np.full(K + 1, c)
    m = criteria(e, t, dt, "sum")
    assert m["ISE"] == pytest.approx((K + 1) * c**2)
    assert m["IAE"] == pytest.approx((K + 1) * abs(c))
    assert m["ITSE"] == pytest.approx(c**2 * dt * K * (K + 1) / 2)
    assert m["ITAE"] == pytest.approx(abs(c) * dt * K * (K + 1) / 2)
    mi = criteria(e, t, dt, "integral")
    assert all(mi[k] == pytest.approx(m[k] * dt) for k in m)


def test_exponential_error_approaches_integral():
    # e(t) = exp(-t): int e^2 = 1/2, int |e| = 1, int t e^2 = 1/4, int t |e| = 1
    dt = 1e-3
    t = np.arange(0, 30, dt)
    m = criteria(np.exp(-t), t, dt, "integral")
    assert m["ISE"] == pytest.approx(0.5, rel=2e-3)
    assert m["IAE"] == pytest.approx(1.0, rel=2e-3)
    assert m["ITSE"] == pytest.approx(0.25, rel=2e-3)
    assert m["ITAE"] == pytest.approx(1.0, rel=2e-3)


def test_mimo_sums_channels():
    t = np.arange(5.0)
    e = np.column_stack([np.ones(5), 2 * np.ones(5)])
    m = criteria(e, t, 1.0)
    assert m["ISE"] == pytest.approx(5 * (1 + 4)) and m["IAE"] == pytest.approx(15)


def test_rmse_effort_smoothness_timing():
    x = np.zeros((4, 2))
    xh = np.array([[1, 0], [1, 0], [-1, 0], [np.nan, 0]])
    assert np.allclose(rmse(x, xh), [1.0, 0.0])
    u = np.array([[1.0], [2.0], [2.0]])
    assert effort(u, 0.1) == pytest.approx(9.0)
    assert effort(u, 0.1, "integral") == pytest.approx(0.9)
    assert smoothness(u, np.array([0.0])) == pytest.approx(1 + 1 + 0)
    tm = timing(np.array([1e-3, 2e-3, 3e-3, np.nan]))
    assert tm["time_median_ms"] == pytest.approx(2.0) and tm["time_max_ms"] == pytest.approx(3.0)


def test_unknown_convention():
    with pytest.raises(ConfigError, match="convention"):
        criteria(np.zeros(3), np.arange(3.0), 1.0, "mean")


def _offset_run(plant, offset, duration):
    """A real closed-loop record of ``plant`` whose controlled states are moved to the set
    point plus ``offset`` (in the state's own unit) at every sample."""
    from dataclasses import replace

    from conftest import ConstantController

    from nmpcbench.core.simulate import simulate

    run = simulate(plant, ConstantController(plant.u0), 0, duration=duration)
    assert run.status == "ok"
    x = run.x.copy()
    x[:, list(plant.reference.indices)] = run.r + offset
    return replace(run, x=x)


def test_time_is_counted_in_the_plant_unit_minutes_for_the_cstr(cstr):
    from nmpcbench.core.metrics import evaluate

    c, K = 0.01, 20  # mol/l; 20 steps of 0.05 min
    m = evaluate(_offset_run(cstr, -c, K * cstr.dt), "sum")
    assert cstr.time_unit == "min" and cstr.dt == pytest.approx(0.05)
    assert m["ISE"] == pytest.approx((K + 1) * c**2, rel=1e-12)
    # t_k = k dt in minutes: sum_k t_k = dt K (K+1) / 2 = 10.5 min (630 if it were seconds)
    assert m["ITSE"] == pytest.approx(c**2 * 10.5, rel=1e-12)
    assert m["ITAE"] == pytest.approx(c * 10.5, rel=1e-12)
    mi = evaluate(_offset_run(cstr, -c, K * cstr.dt), "integral")
    assert mi["ITSE"] == pytest.approx(c**2 * 10.5 * 0.05, rel=1e-12)


def test_quadrotor_criteria_are_in_degrees(quad1):
    from nmpcbench.core.metrics import evaluate

    K, deg = 10, 1.5
    m = evaluate(_offset_run(quad1, np.radians(deg), K * quad1.dt), "sum")
    n_c = len(quad1.reference.indices)
    assert n_c == 3 and quad1.reference.report_unit == "deg"
    assert m["ISE"] == pytest.approx((K + 1) * n_c * deg**2, rel=1e-12)
    assert m["IAE"] == pytest.approx((K + 1) * n_c * deg, rel=1e-12)


def test_a_run_that_leaves_the_box_at_its_last_sample_has_no_numbers(cart):
    from conftest import ConstantController

    from nmpcbench.core.metrics import CRITERIA, evaluate
    from nmpcbench.core.simulate import simulate

    first = simulate(cart, ConstantController([4.5]), 0, duration=40.0)
    k = first.diverged_at
    assert first.status == "diverged" and k >= 2
    run = simulate(cart, ConstantController([4.5]), 0, duration=k * cart.dt)
    assert run.status == "diverged" and run.diverged_at == run.n_steps  # the last sample
    assert np.all(np.isfinite(run.x))  # every sample finite: only the box says it diverged
    m = evaluate(run)
    numbers = [*CRITERIA, "effort", "smoothness"] + [k for k in m if k.startswith("rmse_")]
    assert len(numbers) == 6 + cart.n and all(np.isnan(m[k]) for k in numbers)
    assert np.isfinite(m["time_median_ms"])  # its compute time still counts


def test_effort_deviation_and_absolute_on_hand_made_inputs():
    from nmpcbench.core.metrics import effort_deviation

    u = np.array([[1.0, 0.0], [2.0, 1.0], [2.0, -1.0]])
    u_ss = np.array([[1.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    assert effort_deviation(u, u_ss, 0.1) == pytest.approx(0 + (1 + 1) + (1 + 1))
    assert effort_deviation(u, u_ss, 0.1, "integral") == pytest.approx(0.4)
    assert effort(u, 0.1) == pytest.approx(1 + 4 + 1 + 4 + 1)
    u_ss[2, 1] = np.nan  # a plateau without a steady state: no number, no crash
    assert np.isnan(effort_deviation(u, u_ss, 0.1))


def test_effort_is_zero_for_a_run_sitting_at_the_steady_state_input():
    from nmpcbench.core.metrics import evaluate
    from nmpcbench.core.simulate import simulate
    from nmpcbench.core.steady import SteadyInputs
    from nmpcbench.plugins.registry import create_controller, create_plant

    plant = create_plant("cstr", "15min")
    steady = SteadyInputs.of(plant)
    assert steady.setpoints == ((0.10,), (0.11,)) and steady.reasons == ("", "")
    from scipy.optimize import brentq

    for (c,), u in zip(steady.setpoints, steady.inputs, strict=True):
        # oracle: the CSTR's own drift vanishes at C = c with some T and this qc
        def dC(T, c=c, u=u):
            return float(plant.f(np.array([c, T]), np.array(u))[0])

        T = brentq(dC, 400.0, 480.0)
        assert abs(float(plant.f(np.array([c, T]), np.array(u))[1])) < 1e-4  # K/min
    run = simulate(plant, create_controller("steady"), 0)
    m = evaluate(run, steady=steady, band=plant.success_band)
    assert m["effort"] == 0.0
    assert m["effort_abs"] == pytest.approx(float(np.sum(run.u**2)), rel=1e-12)
    # the same run against a constant u0: its effort is the squared distance to each u_ss
    u_ss = steady.along(run.r[:run.n_steps])
    u0 = np.broadcast_to(plant.u0, run.u.shape)
    from dataclasses import replace

    m0 = evaluate(replace(run, u=np.array(u0)), steady=steady)
    assert m0["effort"] == pytest.approx(float(np.sum((u0 - u_ss) ** 2)), rel=1e-12)
    assert np.isnan(evaluate(run)["effort"])  # no steady-state inputs given: NaN, not a guess


def test_effort_is_nan_with_the_reason_where_a_set_point_has_no_steady_state():
    from nmpcbench.core.metrics import evaluate
    from nmpcbench.core.simulate import simulate
    from nmpcbench.core.steady import SteadyInputs
    from nmpcbench.plugins.registry import create_controller, create_plant

    plant = create_plant("cstr", "15min", u_min=[100.0], u_max=[104.0],
                         staircase=[0.10, 0.12, 0.10])
    steady = SteadyInputs.of(plant)
    assert steady.reasons[0] == "" and "no steady state of cstr" in steady.reasons[1]
    assert steady.describe()["u_ss"][1]["u"] is None
    run = simulate(plant, create_controller("hold"), 0, duration=1.0)  # first plateau only
    assert np.isfinite(evaluate(run, steady=steady)["effort"])
    run = simulate(plant, create_controller("hold"), 0)
    assert np.isnan(evaluate(run, steady=steady)["effort"])


def test_quantity_names_are_built_and_parsed_in_one_place():
    from nmpcbench.core.constraints import violation_metrics
    from nmpcbench.core.metrics import (
        ALL_CONSTRAINTS,
        parse_violation,
        quantities,
        violation_name,
    )

    cons = [{"key": "T_max", "scale": 1.0}, {"key": "x_1_min", "scale": 2.0}]
    written = violation_metrics(np.zeros((3, 2)), cons, 0.1)  # the names evaluate records
    keys = [ALL_CONSTRAINTS, "T_max", "x_1_min"]
    names = quantities(["C", "T"], keys)
    assert [q for q in names if q.startswith("viol_")] == list(written)
    assert names[:6] == ["ISE", "IAE", "ITSE", "ITAE", "rmse_C", "rmse_T"]
    for key in keys:  # underscores inside a key survive the round trip
        for stat in ("steps", "max", "integral"):
            assert parse_violation(violation_name(key, stat)) == (key, stat)
    assert parse_violation("viol_T_max_mean") is None and parse_violation("ISE") is None
    assert quantities(["C"], keys, regressed=True) == ["ISE", "IAE", "ITSE", "ITAE", "rmse_C",
                                                       "effort", "smoothness"]
