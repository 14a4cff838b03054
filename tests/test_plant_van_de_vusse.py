"""Van de Vusse CSTR: the classic steady state of Chen et al. (1995), its linearization, and a
controller reaching the set point.

Measured (seeds 0-1): NMPC (SQP, EKF) tail errors <= 0.001 mol/l in cB and 0.04 K in T against
the bands 0.01 mol/l and 0.5 K; LQG the same within 1e-4.
"""

import numpy as np
import pytest

from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import simulate
from nmpcbench.plants import van_de_vusse as vdv
from nmpcbench.plugins.registry import create_controller, create_plant


def _jacobian(plant, x, u):
    import casadi as ca

    xs = ca.SX.sym("x", plant.n)
    return np.asarray(ca.Function("J", [xs], [ca.jacobian(plant.f(xs, u), xs)])(x))


def test_classic_steady_state_of_chen_et_al():
    x = vdv.steady_state(vdv.CLASSIC_INPUT)
    # printed as cA = 2.14, cB = 1.09 mol/l, T = 114.2, TK = 112.9 C: agree to those digits
    assert np.all(np.abs(x - vdv.CLASSIC_STATE) <= [0.005, 0.005, 0.05, 0.05])
    plant = create_plant("van_de_vusse")
    np.testing.assert_allclose(plant.x0, x)
    np.testing.assert_allclose(np.asarray(plant.f(x, plant.u0)).ravel(), 0, atol=1e-9)


def _dompc_rhs(x, u, T_in=130.0, V_R=10.01):
    """do-mpc's examples/CSTR/template_model.py (v5.1.1, alpha = beta = 1) transcribed from its
    source, in numpy: an independent source of the equations (time in h, Q_dot in kJ/h)."""
    C_a, C_b, T_R, T_K = x
    F, Q_dot = u
    K0_ab, K0_bc, K0_ad = 1.287e12, 1.287e12, 9.043e9
    E_A_ab, E_A_bc, E_A_ad = 9758.3, 9758.3, 8560.0
    H_R_ab, H_R_bc, H_R_ad = 4.2, -11.0, -41.85
    Rou, Cp, Cp_k, A_R, m_k, K_w = 0.9342, 3.01, 2.0, 0.215, 5.0, 4032.0
    C_A0 = (5.7 + 4.5) / 2.0
    K_1 = K0_ab * np.exp(-E_A_ab / (T_R + 273.15))
    K_2 = K0_bc * np.exp(-E_A_bc / (T_R + 273.15))
    K_3 = K0_ad * np.exp(-E_A_ad / (T_R + 273.15))
    T_dif = T_R - T_K
    return np.array([
        F * (C_A0 - C_a) - K_1 * C_a - K_3 * C_a**2,
        -F * C_b + K_1 * C_a - K_2 * C_b,
        (K_1 * C_a * H_R_ab + K_2 * C_b * H_R_bc + K_3 * C_a**2 * H_R_ad) / (-Rou * Cp)
        + F * (T_in - T_R) + K_w * A_R * (-T_dif) / (Rou * Cp * V_R),
        (Q_dot + K_w * A_R * T_dif) / (m_k * Cp_k)])


#: Chen et al.'s classic values where do-mpc's example differs (the plant module's docstring)
CLASSIC = {"T_in": 104.9, "V_R": 10.0}


def _central_jacobian(f, x, h=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h * max(1.0, abs(x[i]))
        cols.append((f(x + e) - f(x - e)) / (2 * e[i]))
    return np.column_stack(cols)


@pytest.mark.parametrize("case,params", [(None, CLASSIC), ("dompc", {})])
def test_the_equations_are_do_mpcs(case, params):
    """The right-hand side equals do-mpc's own transcription at random states and inputs."""
    plant = create_plant("van_de_vusse", case) if case else create_plant("van_de_vusse")
    rng = np.random.default_rng(10000)
    for _ in range(20):
        x = np.array([rng.uniform(0.5, 4), rng.uniform(0.1, 2), rng.uniform(90, 140),
                      rng.uniform(90, 140)])
        u = np.array([rng.uniform(5, 35), rng.uniform(-8500, 0)])
        np.testing.assert_allclose(np.asarray(plant.f(x, u)).ravel(), _dompc_rhs(x, u, **params),
                                   rtol=1e-12, atol=1e-9)


def test_linearization_is_stable_and_the_gain_to_cB_changes_sign():
    plant = create_plant("van_de_vusse")
    eig = np.sort(np.linalg.eigvals(_jacobian(plant, plant.x0, plant.u0)))
    assert np.all(np.abs(eig.imag) < 1e-9)
    # the same eigenvalues from do-mpc's equations, differentiated by central differences
    J = _central_jacobian(lambda x: _dompc_rhs(x, plant.u0, **CLASSIC), np.asarray(plant.x0))
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(J).real), eig.real, rtol=1e-5)
    np.testing.assert_allclose(eig.real, [-117.8, -37.4, -20.5, -13.7], rtol=0.01)
    # steady-state cB over F/V at the classic Q_K: rises to the operating point, then falls
    cB = [vdv.steady_state((fv, vdv.CLASSIC_INPUT[1]))[1] for fv in (12.0, 14.19, 17.0)]
    assert cB[0] < cB[1] and cB[2] < cB[1]


def test_the_set_point_has_two_input_branches():
    for u in ((6.03, -1420.0), (20.77, -3035.0)):
        _, cB, T, _ = vdv.steady_state(u, guess=(2.0, 1.0, 110.0, 108.0))
        assert cB == pytest.approx(1.0, abs=0.005) and T == pytest.approx(110.0, abs=0.05)


def test_nmpc_and_lqg_reach_the_set_point():
    plant = create_plant("van_de_vusse")
    for seed in range(2):
        run = simulate(plant, create_controller("nmpc", {"solver": "sqp"}), seed)
        assert classify(run, plant) == "success"
    run = simulate(plant, create_controller("lqr"), 0)
    assert classify(run, plant) == "success"
    assert np.all(run.u >= plant.u_min) and np.all(run.u <= plant.u_max)
