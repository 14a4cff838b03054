"""Cart-pole: equilibria, the upright eigenvalues, conservation laws of the unforced equations,
controllers stabilizing and swinging up.

Measured (seeds 0-3, ``stabilize``): LQG tail errors <= 0.04 m and 0.026 rad, NMPC (50 steps,
SQP) <= 0.044 m and 0.026 rad (bands 0.1 m, 0.05 rad). NMPC with its default 10 steps (0.2 s)
lets the cart run off the box. ``swingup``: NMPC (IPOPT, 75 steps = 1.5 s) succeeded in 4 of 4
seeds, within 1.8 m of the track's centre; with 50 steps it swung up but left the 2.4 m track.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def _eig(plant, x):
    import casadi as ca

    xs = ca.SX.sym("x", 4)
    return np.linalg.eigvals(np.asarray(ca.Function("J", [xs], [ca.jacobian(plant.f(xs, 0.0),
                                                                              xs)])(x)))


def test_equilibria_and_upright_eigenvalues():
    plant = create_plant("cart_pole")
    M, m, lh, g = 1.0, 0.1, 0.5, 9.8
    lam = np.sqrt(g / (lh * (4 / 3 - m / (M + m))))
    assert lam == pytest.approx(3.97, abs=0.005)
    for theta in (0.0, np.pi, -np.pi):
        x = np.array([0.7, 0.0, theta, 0.0])
        np.testing.assert_allclose(np.asarray(plant.f(x, [0.0])).ravel(), 0, atol=1e-12)
    up = np.sort_complex(_eig(plant, np.zeros(4)))
    np.testing.assert_allclose(up, [-lam, 0, 0, lam], atol=1e-9)
    down = _eig(plant, np.array([0.0, 0.0, np.pi, 0.0]))
    np.testing.assert_allclose(np.sort(np.abs(down.imag)), [0, 0, lam, lam], atol=1e-9)
    assert np.all(np.abs(down.real) < 1e-9)


def test_unforced_motion_conserves_energy_and_momentum():
    """The equations follow from the Lagrangian of a cart and a uniform rod: without force,
    energy and horizontal momentum are constant (an independent check of the signs)."""
    plant = create_plant("cart_pole")
    M, m, lh, g = 1.0, 0.1, 0.5, 9.8

    def energy_momentum(x):
        v, th, om = x[1], x[2], x[3]
        E = (0.5 * (M + m) * v**2 + m * lh * v * om * np.cos(th) + 0.5 * 4 / 3 * m * lh**2 * om**2
             + m * g * lh * np.cos(th))
        return E, (M + m) * v + m * lh * om * np.cos(th)

    sol = solve_ivp(lambda _t, x: np.asarray(plant.f(x, [0.0])).ravel(), (0, 3),
                    [0.0, 0.3, 2.5, -1.0], rtol=1e-11, atol=1e-11)
    E0, P0 = energy_momentum(sol.y[:, 0])
    E1, P1 = energy_momentum(sol.y[:, -1])
    assert abs(sol.y[2, -1] - 2.5) > 0.5  # it did swing
    assert E1 == pytest.approx(E0, abs=1e-8) and P1 == pytest.approx(P0, abs=1e-8)
    # pushing the cart forward tips the pole backwards
    d = np.asarray(plant.f(np.zeros(4), [1.0])).ravel()
    assert d[1] > 0 and d[3] < 0


def test_lqg_and_nmpc_stabilize():
    plant = create_plant("cart_pole", "stabilize")
    for name, params in (("lqr", {}), ("nmpc", {"solver": "sqp", "horizon": 50})):
        run = simulate(plant, create_controller(name, params), 0)
        assert classify(run, plant) == "success", name


def test_failure_modes():
    plant = create_plant("cart_pole", "swingup")
    modes = {mode.name: mode.test for mode in plant.failure_modes}
    assert modes["fallen"](np.array([0.0, 0.0, np.pi, 0.0]))
    assert modes["wound"](np.array([0.0, 0.0, 2 * np.pi + 0.01, 0.0]))
    assert not modes["wound"](np.zeros(4)) and not modes["fallen"](np.zeros(4))


@pytest.mark.slow
def test_nmpc_swings_up():
    plant = create_plant("cart_pole", "swingup")
    loop = ClosedLoop(plant, create_controller("nmpc", {"horizon": 75}))  # reset per seed
    for seed in range(2):
        run = loop.run(seed)
        assert classify(run, plant) == "success"
        assert np.max(np.abs(run.x[:, 0])) < 2.4  # on the track
