"""MPPI's and PF-MPC's defaults on plants without a paper row (defaults that must work on any
plant): the ancillary
LQR law (controllers/ancillary.py), the law sample / particle in every batch, the fallback
where no law exists, and the paper's problems left as they were.

Closed-loop checks use two held-out seeds (10000, 10001) of the test-only hot process, where the
plain algorithms failed every run of 10000-10009 (MPPI 0/10, PF-MPC 0/10) and the defaults
succeeded in 10/10 (benchmarks/defaults_sampling_adaptive.py).
"""

import dataclasses

import numpy as np
import pytest
from plants_testonly import hot_process, inverted_pendulum, oscillator

import nmpcbench as nb
from nmpcbench.controllers.ancillary import lqr_law
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, make_problem, simulate
from nmpcbench.core.steady import operating_point
from nmpcbench.plugins.registry import create_controller, create_plant

SEEDS = (10000, 10001)
OLD = {"mppi": {"feedback": "none", "law_sample": False},
       "pfmpc": {"feedback": "none", "law_particle": False, "x0": "particles"}}


def _unreachable_oscillator() -> nb.Plant:
    """The oscillator sent to p = 1 m: u_ss = 4 against |u| <= 2, so no steady state."""
    p = oscillator()
    return dataclasses.replace(p, reference=nb.Reference.constant((0,), 1.0, report_unit="m"))


def test_the_law_is_lqr_at_every_set_point():
    plant = create_plant("cstr", "15min")  # a staircase: three set points
    law, why = lqr_law(make_problem(plant), "test")
    assert law is not None and why == ""
    assert len(law.setpoints) >= 2 and np.allclose(law.offsets[0], 0.0)
    for sp, c in zip(law.setpoints, law.offsets, strict=True):
        x_ss, u_ss = operating_point(plant, np.asarray(sp))
        u_first = np.asarray(law.function(x_ss, plant.u0)).ravel()
        assert np.allclose(u_first + c, u_ss, rtol=1e-9, atol=1e-9 * np.abs(u_ss).max())
        window = np.tile(sp, (3, 1))
        assert np.allclose(law.corrections(window), np.tile(c, (3, 1)))
    assert np.allclose(law.corrections(np.full((2, 1), -123.0)), 0.0)  # no set point: zero


@pytest.mark.parametrize("name", ["mppi", "pfmpc"])
def test_feedback_on_new_plants_and_not_on_the_papers(name):
    for make in (oscillator, inverted_pendulum, hot_process):
        ctrl = create_controller(name)
        ctrl.build(make_problem(make()))
        d = ctrl.describe()
        assert d["feedback_used"] == "lqr" and "feedback_law" in d
    paper = create_controller(name, {"estimator": "ekf"} if name == "pfmpc" else {})
    paper.build(make_problem(create_plant("cstr", "6.5min")))
    assert paper.describe()["feedback_used"] == "none" and paper.law is None


@pytest.mark.parametrize("name", ["mppi", "pfmpc"])
def test_no_law_falls_back_or_refuses(name):
    plant = _unreachable_oscillator()
    with pytest.raises(ConfigError, match="no LQR law"):
        create_controller(name, {"feedback": "lqr"}).build(make_problem(plant))
    ctrl = create_controller(name)
    ctrl.build(make_problem(plant))
    assert ctrl.law is None and ctrl.describe()["feedback_used"].startswith("none (")


def test_mppi_batch_holds_the_plan_and_the_law():
    plant = hot_process()
    ctrl = create_controller("mppi")
    simulate(plant, ctrl, SEEDS[0], duration=5 * plant.dt)
    ro = ctrl.ro
    expected = np.clip(ctrl.law.corrections(ro.r.reshape(ctrl.Tp, -1)), ctrl.lo, ctrl.hi)
    assert np.array_equal(ro.U[-1], expected)
    assert not np.array_equal(ro.U[1], ro.U[0])  # the others are perturbed


def test_mppi_law_sample_without_the_law_is_u_ss():
    plant = hot_process()
    ctrl = create_controller("mppi", {"feedback": "none", "law_sample": True})
    simulate(plant, ctrl, SEEDS[0], duration=3 * plant.dt)
    u_ss = operating_point(plant, np.asarray(plant.reference.values[0]))[1]
    assert ctrl.law is None and ctrl.describe()["law_sample_used"] is True
    assert np.allclose(ctrl.ro.U[-1], np.tile(u_ss, (ctrl.Tp, 1)))


@pytest.mark.parametrize("name", ["mppi", "pfmpc"])
def test_defaults_succeed_on_the_hot_process_where_the_plain_ones_fail(name):
    plant = hot_process()
    new = ClosedLoop(plant, create_controller(name))
    old = ClosedLoop(plant, create_controller(name, OLD[name]))
    for seed in SEEDS:
        assert classify(new.run(seed), plant) == "success"
        assert classify(old.run(seed), plant) != "success"


def test_mppi_adapted_sigma_stays_in_its_bounds():
    plant = hot_process()
    ctrl = create_controller("mppi", {"adapt": 0.5, "sigma_bounds": (0.01, 0.05)})
    run = simulate(plant, ctrl, SEEDS[0], duration=10.0)
    sig = np.array([i["sigma"] for i in run.info]) / (plant.u_max - plant.u_min)[0]
    assert np.all(sig >= 0.01 - 1e-12) and np.all(sig <= 0.05 + 1e-12)
    assert sig[-1] < 0.1  # left the fixed 0.1 at once: the bound applies from the first step
    fixed = simulate(plant, create_controller("mppi"), SEEDS[0], duration=10.0)
    assert all("sigma" not in i for i in fixed.info)  # the fixed sigma is not recorded
    assert np.allclose(create_controller("mppi").config.sigma, 0.1)


@pytest.mark.parametrize("name,params,match", [
    ("mppi", {"adapt": 1.5}, "adapt"),
    ("mppi", {"sigma_bounds": (0.3, 0.01)}, "sigma_bounds"),
    ("mppi", {"sigma_bounds": (0.0, 0.1)}, "sigma_bounds"),
    ("mppi", {"feedback": "pid"}, "feedback"),
    ("pfmpc", {"feedback": "pid"}, "feedback"),
])
def test_bad_options(name, params, match):
    with pytest.raises(ConfigError, match=match):
        create_controller(name, params)


@pytest.mark.parametrize("name", ["mppi", "pfmpc"])
def test_deterministic_on_the_law(name):
    plant = inverted_pendulum()
    a, b, c = (simulate(plant, create_controller(name), seed, duration=1.0)
               for seed in (SEEDS[0], SEEDS[0], SEEDS[1]))
    assert np.array_equal(a.u, b.u) and not np.array_equal(a.u, c.u)


def test_pfmpc_first_rate_term_is_in_the_corrections_space():
    """With the law the particles are corrections, so the rollout's previous decision at k = 0
    is the correction that reproduces u0 at the estimate, u0 - u_law(x_hat), as the particles'
    start (and MPPI's ``u_dec``): not the input u0 itself, which the rate term would compare
    to a correction."""
    plant = oscillator()
    ctrl = create_controller("pfmpc")
    problem = make_problem(plant)
    ctrl.build(problem)
    ctrl.reset(np.random.default_rng(SEEDS[0]))
    step = ctrl.step(0, problem.model.measure(plant.x0, np.zeros(problem.model.ny)))
    u_law = np.asarray(ctrl.law.function(step.x_hat, plant.u0)).ravel()
    assert np.abs(u_law).max() > 0.1  # the check below can tell the two apart
    np.testing.assert_allclose(ctrl.ro.u_prev, plant.u0 - u_law, rtol=1e-12, atol=1e-12)


def test_mppi_law_sample_on_the_plants_stabilizer_is_refused():
    """With the plant's own stabilizer (and so no LQR law) the samples are corrections on top
    of it and no law sample is made: an explicit ``law_sample = true`` says so at build instead
    of being recorded as used."""
    plant = create_plant("quadrotor", "case2")  # the plant with a stabilizer (Appendix A)
    ctrl = create_controller("mppi", {"stabilizer": True, "law_sample": True})
    with pytest.raises(ConfigError, match="law_sample"):
        ctrl.build(make_problem(plant))
    default = create_controller("mppi", {"stabilizer": True})
    default.build(make_problem(plant))
    assert default.describe()["law_sample_used"] is False
