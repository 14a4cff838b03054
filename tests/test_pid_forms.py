"""The paper's Table 4 gains in discrete PID forms: which are stable, checked on the linearized
closed loop (``pid_design.closed_loop_matrix``), which is itself checked against the PID code."""

import numpy as np
import pytest

from nmpcbench.controllers.linearization import design_point
from nmpcbench.controllers.pid_design import (
    closed_loop_matrix,
    input_gains_on_rates,
    rate_states,
    spectral_radius,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import make_problem, simulate
from nmpcbench.plugins.registry import create_controller, create_plant

TABLE4_CART = np.array([11.5]), np.array([4.9]), np.array([3.7])
TABLE4_QUAD = np.full(3, 7.2), np.full(3, 1.2), np.full(3, 3.4)
FORMS = {  # (derivative, integral)
    "default": ("measurement", "backward"),
    "rate_forward": ("rate", "forward"),
}


def _radius(plant, gains, form, scale=1.0):
    derivative, integral = FORMS[form]
    x, u = design_point(plant)
    M = closed_loop_matrix(plant.discretize(), x, u, *(g * scale for g in gains),
                           derivative=derivative, integral=integral, rates=rate_states(plant))
    return spectral_radius(M)


def test_table4_on_the_cart_is_stable_only_with_the_measured_velocity_and_forward_integral():
    cart = create_plant("cart_spring", "16s")  # dt = 0.4 s, linearized at x = 0, u = 0
    assert cart.dt == 0.4
    assert _radius(cart, TABLE4_CART, "default") == pytest.approx(1.94, abs=0.005)
    assert _radius(cart, TABLE4_CART, "rate_forward") == pytest.approx(0.91, abs=0.005)


def _cart_loop_poles(dt, kp, ki, kd, form):
    """The closed-loop poles of the cart, derived independently of ``pid_design`` with
    python-control: the paper's eqs. 23-24 linearized at the origin (K0 = 0.33 N/m, hd =
    1.1 N s/m, M = 1 kg) and Euler-discretized, under the discrete PID law written out here."""
    import control

    K0, hd, M = 0.33, 1.1, 1.0
    A = np.eye(2) + dt * np.array([[0.0, 1.0], [-K0 / M, -hd / M]])
    B = dt * np.array([[0.0], [1.0 / M]])
    if form == "default":  # e = -x1; u = kp e + I_k + kd (e_k - e_{k-1}) / dt, I_k backward
        plant = control.ss(A, B, [[1.0, 0.0]], 0.0, dt)
        z = control.tf([1.0, 0.0], [1.0], dt)
        pid = kp + ki * dt * z / (z - 1) + kd * (z - 1) / (dt * z)
        return control.poles(control.feedback(pid * plant, 1))
    # rate_forward: u = -kp x1 - kd x2 + I_k, I_{k+1} = I_k - ki dt x1 (the measured velocity)
    plant = control.ss(A, B, np.eye(2), np.zeros((2, 1)), dt)
    pid = control.ss([[1.0]], [[-ki * dt, 0.0]], [[1.0]], [[-kp, -kd]], dt)
    return control.poles(control.feedback(plant, pid, sign=1))


@pytest.mark.parametrize("form,radius", [("default", 1.94), ("rate_forward", 0.91)])
def test_the_cart_radii_agree_with_an_independent_derivation(form, radius):
    cart = create_plant("cart_spring", "16s")
    gains = [g[0] for g in TABLE4_CART]
    independent = float(np.max(np.abs(_cart_loop_poles(cart.dt, *gains, form))))
    assert independent == pytest.approx(radius, abs=0.005)
    assert _radius(cart, TABLE4_CART, form) == pytest.approx(independent, rel=1e-9)


def test_table4_on_the_quadrotor_is_stable_only_scaled_by_the_inertias():
    quad = create_plant("quadrotor", "case2")
    inertia = 1 / input_gains_on_rates(quad)
    np.testing.assert_allclose(inertia, [0.028, 0.031, 0.044])
    for form in FORMS:
        assert _radius(quad, TABLE4_QUAD, form) > 3.0
        assert _radius(quad, TABLE4_QUAD, form, inertia) == pytest.approx(0.982, abs=0.005)


def test_paper_scaled_gains_are_table4_times_the_inertias():
    pid = create_controller("pid", {"gains": "paper_scaled", "derivative": "rate",
                                    "integral": "forward"})
    pid.build(make_problem(create_plant("quadrotor", "case1")))
    np.testing.assert_allclose(pid.kp, 7.2 * np.array([0.028, 0.031, 0.044]))
    np.testing.assert_allclose(pid.kd, 3.4 * np.array([0.028, 0.031, 0.044]))
    pid.build(make_problem(create_plant("cart_spring", "6s")))  # M = 1 kg: Table 4 unchanged
    assert (pid.kp[0], pid.ki[0], pid.kd[0]) == pytest.approx((11.5, 4.9, 3.7))


def test_rate_forms_need_a_rate_state():
    cstr = make_problem(create_plant("cstr", "6.5min"))  # dC/dt is not a state
    with pytest.raises(ConfigError, match=r"derivative = 'rate' needs .* dC/dt .* "
                                          r"use derivative = 'measurement'"):
        create_controller("pid", {"derivative": "rate"}).build(cstr)
    with pytest.raises(ConfigError, match=r"gains = 'paper_scaled' needs .* use gains = 'paper'"):
        create_controller("pid", {"gains": "paper_scaled"}).build(cstr)


@pytest.mark.parametrize("form", [("measurement", "backward", 0.0), ("error", "forward", 0.0),
                                  ("rate", "forward", 0.0), ("rate", "backward", 0.8),
                                  ("measurement", "forward", 0.8)])
def test_the_closed_loop_matrix_is_the_pid_code_linearized(form):
    """A noise-free cart started 1 um off the origin with u0 = 0 (the operating point) follows
    z_{k+1} = M z_k to first order; stable and unstable forms alike."""
    derivative, integral, tau_d = form
    cart = create_plant("cart_spring", "6s", sigma_w=0.0, sigma_v=0.0, x0=[1e-6, 0.0],
                        u0=[0.0])
    kp, ki, kd = (g[0] for g in TABLE4_CART)
    run = simulate(cart, create_controller("pid", {
        "kp": kp, "ki": ki, "kd": kd, "derivative": derivative, "integral": integral,
        "tau_d": tau_d, "estimator": "true"}), 0, duration=4.0)
    M = closed_loop_matrix(cart.discretize(), np.zeros(2), np.zeros(1), *TABLE4_CART,
                           derivative=derivative, integral=integral, tau_d=tau_d,
                           rates=rate_states(cart))
    z = np.array([1e-6, 0.0, 0.0, 1e-6, 0.0])  # x, I_prev, c_prev = c_0, d_prev
    for k in range(run.n_steps):
        np.testing.assert_allclose(run.x[k], z[:2], rtol=1e-4, atol=1e-15, err_msg=f"step {k}")
        z = M @ z
