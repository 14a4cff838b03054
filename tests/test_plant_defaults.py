"""Every controller works on a plant the paper's tables do not cover, with defaults derived from
the plant: the README's first-order tank and a non-linear, open-loop-unstable pendulum
(tests/plant_helpers.py).

Measured with defaults (seeds 0-4; the README's tank / the pendulum, successes by the plant's
band): NMPC 5/5 and 5/5, PID 5/5 and 5/5, LQR 5/5 and 5/5; steady 5/5 and diverged; hold
off-target and diverged; MPPI 5/5 and 1/5, PF-MPC 5/5 and 3/5 as plain algorithms, 5/5 and
5/5 each on their default LQR law (controllers/ancillary.py); CACC (paper variant) 0/5 and
diverged (since its default falls back to an EKF where the colony's one-sample innovation does
not see every state, the pendulum's rate: off target in 5/5 instead of diverged). The test
requires what must hold (NMPC, PID and LQR regulate both, the baselines behave as their
definition says) on two seeds, that MPPI and PF-MPC regulate both, that CACC's default
estimator falls back to an EKF on the pendulum and keeps it from diverging, and that every
controller's inputs stay finite.
"""

import numpy as np
import pytest
from plant_helpers import pendulum, readme_tank

from nmpcbench.controllers.cacc.config import Config as CaccConfig
from nmpcbench.controllers.cacc.config import resolve
from nmpcbench.controllers.cacc.defaults import band_sensitivity
from nmpcbench.controllers.linearization import (
    HORIZON_MAX_STEPS,
    default_horizon,
    dominant_time_constant,
    integrating,
    linearize,
    operating_point,
    plant_horizon,
)
from nmpcbench.controllers.paper import table2_horizon
from nmpcbench.controllers.pid_design import closed_loop_matrix, rule_gains, spectral_radius
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, make_problem, simulate
from nmpcbench.plugins import registry
from nmpcbench.plugins.registry import create_controller, create_plant

PLANTS = {"tank": readme_tank, "pendulum": pendulum}
MUST_REGULATE = ("nmpc", "pid", "lqr")


@pytest.fixture(scope="module", params=sorted(PLANTS))
def plant(request):
    return PLANTS[request.param]()


@pytest.mark.parametrize("name", registry.names("controller"))
def test_every_controller_runs_with_defaults(plant, name):
    loop = ClosedLoop(plant, create_controller(name))
    outcomes = []
    for seed in (0, 1):
        run = loop.run(seed)
        assert np.all(np.isfinite(run.u[: (run.diverged_at or run.n_steps)]))
        outcomes.append(classify(run, plant))
    if name in MUST_REGULATE:
        assert outcomes == ["success", "success"], outcomes
    if name == "hold":  # the tank drains towards 0 (u0 = 0); the pendulum falls
        assert outcomes == (["off_target"] * 2 if plant.name == "tank" else ["diverged"] * 2)
    if name == "steady":  # exact steady input: the stable tank settles, the pendulum falls
        assert outcomes == (["success"] * 2 if plant.name == "tank" else ["diverged"] * 2)
    if name in ("mppi", "pfmpc"):  # 5/5 on seeds 0-4 on both (docstring)
        assert outcomes == ["success", "success"], outcomes
    if name == "cacc":
        # the colony estimates the tank's one state itself; the pendulum's rate is not seen
        # by a one-sample innovation, so the default falls back to an EKF, which keeps the
        # pendulum up (off target, not diverged)
        used = loop.controller.describe()["estimator"]
        assert used == ("colony" if plant.name == "tank" else "ekf")
        assert "diverged" not in outcomes, outcomes


def test_the_plants_are_what_the_tests_need():
    tank, pend = readme_tank(), pendulum()
    lam = np.linalg.eigvals(linearize(pend, *operating_point(pend, np.array([0.1])))[0])
    assert lam.real.max() > 2.5  # open-loop unstable at the set point
    assert tank.success_band == (0.05,) and pend.success_band == (0.02,)


def test_horizon_from_the_plant_and_table2_on_the_papers_problems():
    tank, pend = readme_tank(), pendulum()
    # tank: tau = 1 s, dt = 0.1 s -> 2 tau / dt = 20; pendulum: unstable pole 2.884 /s
    assert dominant_time_constant(np.array([[-1.0]])) == pytest.approx(1.0)
    assert plant_horizon(tank, 0.1) == 20
    tau = 1 / 2.88424486
    assert plant_horizon(pend, 0.05) == int(np.ceil(2 * tau / 0.05))
    assert plant_horizon(tank, 1.0) == 10 and plant_horizon(tank, 0.01) == 40  # the clip
    quad = create_plant("quadrotor", "case1")  # double integrators: no time scale
    assert dominant_time_constant(linearize(quad, quad.x0, quad.u0)[0]) is None
    for name, case in (("cstr", "6.5min"), ("cart_spring", "6s"), ("quadrotor", "case2")):
        p = create_plant(name, case)
        assert default_horizon(make_problem(p)) == table2_horizon(p.problem_id)
    nmpc = create_controller("nmpc")
    nmpc.build(make_problem(tank))
    assert nmpc.describe()["horizon_used"] == 20


def test_an_integrating_plant_gets_the_longest_horizon_but_table2_keeps_its_own():
    cart, quad = create_plant("cart_pole", "stabilize"), create_plant("quadrotor", "case1")
    assert integrating(cart) and integrating(quad)  # the cart's and the attitude's integrators
    assert not integrating(readme_tank()) and not integrating(pendulum())
    assert plant_horizon(cart, cart.dt) == HORIZON_MAX_STEPS == plant_horizon(quad, quad.dt)
    assert default_horizon(make_problem(quad)) == table2_horizon(quad.problem_id) == 8
    for name in ("nmpc", "mppi", "pfmpc"):  # the predictive controllers read default_horizon
        ctrl = create_controller(name, {"estimator": "true"})
        ctrl.build(make_problem(cart))
        assert ctrl.describe()["horizon_used"] == HORIZON_MAX_STEPS, name


def test_pid_rule_places_the_poles_of_the_tank():
    # G(s) = 1 / (s + 1), w = 2 w_p = 2 /s: Kp = 2 w - 1 = 3, Ki = w^2 = 4, Kd = 0, where the
    # input range (0..10) allows Kp |e_0| = 3 x 1
    kp, ki, kd = rule_gains(readme_tank().with_overrides(u_max=[10.0]), 0.1)
    np.testing.assert_allclose([kp[0], ki[0], kd[0]], [3.0, 4.0, 0.0], atol=1e-6)
    # the README's range 0..2 allows Kp <= 2 / |e_0| = 2: w = (a + d) / 2 = (1 + 2) / 2 = 1.5,
    # Kp = 2, Ki = 2.25 (changed with the saturation limit of the rule; was 3 and 4)
    pid = create_controller("pid")
    pid.build(make_problem(readme_tank()))
    assert pid.gains_used == "rule" and pid.kp[0] == pytest.approx(2.0, abs=1e-6)
    assert pid.ki[0] == pytest.approx(2.25, abs=1e-6)
    assert pid.describe()["rule"][0]["limited_by_input_range"] is True


def test_pid_rule_stabilizes_the_pendulum_linearization():
    pend = pendulum()
    kp, ki, kd = rule_gains(pend, pend.dt)
    # second-order fit exact: b = 1, a1 = 0.5, a0 = -9.81 cos(0.1); w = min(2 sqrt|a0|, 0.2/dt)
    w = min(2 * np.sqrt(9.81 * np.cos(0.1)), 0.2 / pend.dt)
    np.testing.assert_allclose([kd[0], kp[0], ki[0]],
                               [3 * w - 0.5, 3 * w**2 + 9.81 * np.cos(0.1), w**3], rtol=1e-6)
    x, u = operating_point(pend, np.array([0.1]))
    M = closed_loop_matrix(pend.discretize(), x, u, kp, ki, kd)
    assert spectral_radius(M) < 0.95


def _plant_from(f_expr, n, name="chain"):
    import casadi as ca

    import nmpcbench as nb

    x, u = ca.SX.sym("x", n), ca.SX.sym("u", 1)
    return nb.Plant(
        name=name, case="default", problem_id=name, description="test",
        states=tuple(nb.Signal(f"x{i}", "m") for i in range(n)), inputs=(nb.Signal("u", "N"),),
        outputs=(nb.Signal("y", "m"),), f=ca.Function("f", [x, u], [f_expr(x, u)]),
        h=ca.Function("h", [x], [x[0]]), G=np.zeros((n, 0)),
        process_noise=nb.NoiseModel("gaussian", ()),
        measurement_noise=nb.NoiseModel("gaussian", (0.01,)), u_min=[-1.0], u_max=[1.0],
        x_min=[-5.0] * n, x_max=[5.0] * n, dt=0.1, duration=1.0, x0=[0.0] * n, u0=[0.0],
        x_hat0=[0.0] * n, P0=[0.01] * n, time_unit="s",
        reference=nb.Reference.constant((0,), 0.0, report_unit="m"), success_band=(0.1,))


def test_what_cannot_be_derived_names_the_parameter_to_set():
    import casadi as ca

    triple = _plant_from(lambda x, u: ca.vertcat(x[1], x[2], u[0] - x[2]), 3)
    with pytest.raises(ConfigError, match=r"relative degree 3 .* set kp, ki and kd"):
        create_controller("pid").build(make_problem(triple))
    cut = _plant_from(lambda x, u: ca.vertcat(-x[0], u[0]), 2, "cut")  # u never reaches x0
    with pytest.raises(ConfigError, match=r"does not move .* set kp, ki and kd"):
        create_controller("pid").build(make_problem(cut))
    with pytest.raises(ConfigError, match=r"gains = 'tuned' has no row for plant tank .*"
                                          r"set kp, ki and kd"):
        create_controller("pid", {"gains": "tuned"}).build(make_problem(readme_tank()))
    create_controller("pid", {"gains": "rule", "kp": 1.0, "ki": 0.0, "kd": 0.0}).build(
        make_problem(triple))  # explicit gains need no rule


def test_cacc_parameters_from_the_plant():
    tank = readme_tank()
    st = resolve(CaccConfig(), tank)
    # T_p = min(20, 16); D = 1 + 16; sigma_v: the input that moves the level one band (0.05)
    # over T_p, below 0.05 x range 2; w_EE = 10 sqrt(0.1) / 0.05
    assert (st.T_p, st.N, st.l_max, st.T_c) == (16, 34, 20, 6)
    assert st.sigma_v == pytest.approx((1 / band_sensitivity(tank, tank.dt, 16)[0],))
    assert st.sigma_v[0] < 0.1
    assert (st.w_TE, st.w_CE, st.w_CS) == (10.0, 0.0, 0.1)
    assert st.w_EE == pytest.approx(10 * np.sqrt(0.1) / 0.05)
    assert resolve(CaccConfig(sigma_v=0.3, T_p=5), tank).sigma_v == 0.3
    paper = resolve(CaccConfig(), create_plant("cstr", "6.5min"))
    assert (paper.T_p, paper.sigma_v, paper.N, paper.w_EE) == (10, 0.01, 20, 10.0)  # Table 2


@pytest.mark.parametrize(("name", "case"), [("cstr", "15min"), ("cart_spring", "6s"),
                                            ("quadrotor", "case1"), ("quadrotor", "case2"),
                                            ("tank", None), ("pendulum", None)])
def test_the_oracle_nmpc_with_the_true_state_runs_on_every_plant(name, case):
    plant = PLANTS[name]() if case is None else create_plant(name, case)
    oracle = create_controller("nmpc", {"estimator": "true"})
    run = simulate(plant, oracle, 0, duration=min(plant.duration, 30 * plant.dt))
    assert oracle.needs_true_state and run.status == "ok"
    np.testing.assert_array_equal(run.x_hat, run.x[:-1])  # it sees the true state


def test_steady_applies_the_steady_input_of_each_set_point():
    cstr = create_plant("cstr", "15min")
    run = simulate(cstr, create_controller("steady"), 0)
    for r in (0.10, 0.11):
        x_ss, u_ss = operating_point(cstr, np.array([r]))
        at = np.isclose(run.r[:-1, 0], r)
        np.testing.assert_allclose(run.u[at, 0], u_ss[0])
        np.testing.assert_allclose(np.asarray(cstr.f(x_ss, u_ss)).ravel(), 0, atol=1e-8)
    hold = simulate(cstr, create_controller("hold"), 0)
    np.testing.assert_array_equal(hold.u, np.tile(cstr.u0, (hold.n_steps, 1)))
    assert np.all(np.isnan(hold.x_hat))
