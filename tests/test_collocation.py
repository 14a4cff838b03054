"""The collocation model: order of accuracy, agreement with an exact solution of the same
equations and with CasADi's collocation integrator, noise, records and bad input."""

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from nmpcbench.core import collocation
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import integrate
from nmpcbench.plugins.registry import create_plant
from nmpcbench.study.schema import model_choice

#: a damped oscillator plus a decaying mode, x' = A x + B u (known solution via expm)
A = np.array([[0.0, 1.0, 0.0], [-4.0, -0.4, 0.0], [0.0, 0.0, -1.5]])
B = np.array([[0.0], [1.0], [0.5]])


def _linear_step(dt, substeps, degree, scheme):
    x, u = ca.SX.sym("x", 3), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.DM(A) @ x + ca.DM(B) @ u])
    xk = collocation.step(f, x, u, dt, substeps, degree, scheme)
    return ca.Function("F", [x, u], [xk])


def _linear_exact(x0, u, T):
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = A, B
    return (expm(M * T) @ np.append(x0, u))[:3]


@pytest.mark.parametrize("degree,scheme,order", [
    (1, "radau", 1), (2, "radau", 3), (3, "radau", 5), (1, "legendre", 2),
    (2, "legendre", 4),
])
def test_order_of_accuracy_on_a_linear_system(degree, scheme, order):
    """Error after T = 2 against the matrix exponential: halving the element divides it by
    2^order (Radau IIA 2d-1, Gauss-Legendre 2d). Newton is exact on a linear system."""
    x0, u, T = np.array([1.0, 0.0, -0.5]), np.array([0.3]), 2.0
    errs = []
    for sub in (4, 8):
        F = _linear_step(0.5, sub, degree, scheme)
        x = x0.copy()
        for _ in range(4):
            x = np.asarray(F(x, u)).ravel()
        errs.append(np.linalg.norm(x - _linear_exact(x0, u, T)))
    ratio = errs[0] / errs[1]
    assert 2 ** order * 0.8 < ratio < 2 ** order * 1.25, (errs, ratio)


def _exact_collocation(plant, x0, u, degree, scheme):
    """The collocation equations of one element solved by a rootfinder to 1e-14."""
    n = plant.n
    Z, xs, us = ca.MX.sym("Z", n * degree), ca.MX.sym("xs", n), ca.MX.sym("u", plant.nu)
    G, x_end = collocation.equations(plant.f, xs, us, plant.dt, degree, scheme, Z)
    rf = ca.rootfinder("rf", "newton", ca.Function("g", [Z, ca.vertcat(xs, us)], [G]),
                       {"abstol": 1e-14})
    z0 = np.tile(x0, degree)
    z = rf(z0, np.append(x0, u))
    return np.asarray(ca.Function("e", [Z, xs], [x_end])(z, x0)).ravel()


@pytest.mark.parametrize("scheme", collocation.SCHEMES)
def test_fixed_newton_matches_the_exact_collocation_solution(scheme):
    """On do-mpc's Van de Vusse case (the stiffest shipped use of collocation) the unrolled
    Newton iterations reach the rootfinder's solution of the same equations."""
    plant = create_plant("van_de_vusse", "dompc")
    model = plant.discretize(None, "collocation", 1, degree=2, scheme=scheme)
    rng = np.random.default_rng(10000)  # held-out states, not a study's seeds
    for _ in range(5):
        x0 = plant.x0 * rng.uniform(0.8, 1.2, plant.n)
        u = rng.uniform(plant.u_min, plant.u_max)
        exact = _exact_collocation(plant, x0, u, 2, scheme)
        assert np.allclose(model.step(x0, u), exact, rtol=0, atol=1e-9 * np.abs(exact).max())


def test_agrees_with_casadis_collocation_integrator():
    """casadi's integrator('collocation') (Radau, degree 3, 2 finite elements) solves the same
    equations with a rootfinder: ours agrees to the rootfinder's tolerance."""
    plant = create_plant("van_de_vusse", "dompc")
    x, u = ca.MX.sym("x", plant.n), ca.MX.sym("u", plant.nu)
    ref = ca.integrator("I", "collocation", {"x": x, "p": u, "ode": plant.f(x, u)}, 0,
                        plant.dt, {"interpolation_order": 3, "collocation_scheme": "radau",
                                   "number_of_finite_elements": 2,
                                   "rootfinder_options": {"abstol": 1e-14}})
    model = plant.discretize(None, "collocation", 2, degree=3, scheme="radau")
    u0 = (plant.u_min + plant.u_max) / 2
    want = np.asarray(ref(x0=plant.x0, p=u0)["xf"]).ravel()
    assert np.allclose(model.step(plant.x0, u0), want, rtol=1e-10, atol=1e-10)


def test_noise_enters_once_as_for_rk4():
    """The noise increment G sqrt(dt) w is added after the drift (module docstring)."""
    plant = create_plant("cstr")
    model = plant.discretize(None, "collocation", 2)
    w = np.full(plant.nw, 0.7)
    want = model.step(plant.x0, plant.u0) + plant.G @ w * np.sqrt(plant.dt)
    assert np.allclose(model.step(plant.x0, plant.u0, w), want, rtol=1e-12, atol=1e-14)


def test_jacobian_matches_finite_differences():
    plant = create_plant("van_de_vusse", "dompc")
    model = plant.discretize(None, "collocation", 1, degree=3, scheme="legendre")
    x0, u0, w0 = plant.x0, (plant.u_min + plant.u_max) / 2, np.zeros(plant.nw)
    A_, B_ = (np.asarray(m) for m in model.F_jac(x0, u0, w0)[:2])
    for i in range(plant.n):
        e = np.zeros(plant.n)
        e[i] = 1e-6 * max(1.0, abs(x0[i]))
        fd = (model.step(x0 + e, u0) - model.step(x0 - e, u0)) / (2 * e[i])
        assert np.allclose(A_[:, i], fd, rtol=1e-5, atol=1e-7)
    assert B_.shape == (plant.n, plant.nu)


def test_choice_is_recorded_with_defaults_and_cached():
    plant = create_plant("cstr")
    m = plant.discretize(None, "collocation")
    assert m.choice == {"method": "collocation", "substeps": 1,
                        "degree": collocation.DEFAULT_DEGREE,
                        "scheme": collocation.DEFAULT_SCHEME}
    assert plant.discretize(None, "collocation", 1, degree=2, scheme="radau") is m
    assert plant.discretize(None, "rk4", 2).choice == {"method": "rk4", "substeps": 2}
    assert model_choice({"method": "collocation", "degree": 3}) == {
        "method": "collocation", "substeps": 1, "degree": 3, "scheme": "radau"}


def test_disturbed_true_plant_with_collocation():
    """The simulator's disturbed step integrates the disturbed drift by collocation too."""
    from nmpcbench.core.disturbance import disturbed_step

    plant = create_plant("cstr")
    F = disturbed_step(plant, plant.dt, "collocation", 1, degree=3, scheme="radau")
    x, u, w = plant.x0, plant.u0, np.zeros(plant.nw)
    nominal = plant.discretize(None, "collocation", 1, degree=3).step(x, u)
    assert np.allclose(np.asarray(F(x, u, w, 0, 0)).ravel(), nominal, rtol=1e-13)
    moved = np.asarray(F(x, u, w, 1.0, 0)).ravel()
    assert np.abs(moved - nominal).max() > 1e-6


@pytest.mark.parametrize("kwargs,match", [
    ({"scheme": "gauss"}, "scheme = 'gauss' is unknown"),
    ({"degree": 0}, "degree = 0 must be a whole number"),
    ({"degree": 2.5}, "degree = 2.5 must be a whole number"),
    ({"degree": True}, "degree = True must be a whole number"),
    ({"order": 2}, "takes degree and scheme, not"),
])
def test_bad_collocation_options(kwargs, match):
    plant = create_plant("cstr")
    with pytest.raises(ConfigError, match=match):
        plant.discretize(None, "collocation", 1, **kwargs)


def test_options_refused_for_explicit_methods():
    plant = create_plant("cstr")
    with pytest.raises(ConfigError, match="takes no"):
        plant.discretize(None, "rk4", 1, degree=2)
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("w", plant.nw)
    with pytest.raises(ConfigError, match="takes no"):
        integrate(plant, x, u, w, plant.dt, "euler", 1, degree=2)


@pytest.mark.parametrize("model,key", [
    ({"method": "collocation", "scheme": "gauss"}, "model.scheme"),
    ({"method": "collocation", "degree": 0}, "model.degree"),
    ({"method": "collocation", "degree": 10}, "model.degree"),
    ({"method": "rk4", "degree": 2}, "model.degree"),
    ({"method": "euler", "scheme": "radau"}, "model.scheme"),
])
def test_study_model_table_bad_input(model, key):
    with pytest.raises(ConfigError, match=key):
        model_choice(model)


@pytest.mark.parametrize("controller", ["mppi", "cacc", "pfmpc"])
def test_sampling_controllers_roll_out_the_collocation_model(controller):
    """The batched rollouts (F_map, codegen) take the collocation expression."""
    from nmpcbench.core.simulate import simulate
    from nmpcbench.plugins.registry import create_controller

    plant = create_plant("cstr")
    model = plant.discretize(None, "collocation", 1)
    run = simulate(plant, create_controller(controller), 0, duration=4 * plant.dt, model=model)
    assert run.status == "ok" and run.meta["model"]["method"] == "collocation"
    assert np.all(np.isfinite(run.u[:-1]))
