"""Quadruple tank: Johansson's (2000) Table II operating points, time constants and the zero
that changes side with the valve settings; controllers reaching the level set points.

Measured (seeds 0-2): ``minphase`` LQG and default NMPC tail errors <= 0.08 cm; ``nonminphase``
LQG <= 0.12 cm, NMPC with a 400 s horizon <= 0.11 cm (band 0.2 cm). Default NMPC (10 steps,
50 s) overflows tank 4 in ``nonminphase``; with 40 or 60 steps it settles off the set point.
"""

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, simulate
from nmpcbench.plants import quadruple_tank as qt
from nmpcbench.plugins.registry import create_controller, create_plant

#: Johansson's time constants T_i = A_i/a_i sqrt(2 h_i/g) at Table II's levels, s
PAPER_T = {"minphase": (62, 90, 23, 30), "nonminphase": (63, 91, 39, 56)}


def _linearization(plant, x):
    xs, us = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    jac = ca.Function("J", [xs, us], [ca.jacobian(plant.f(xs, us), xs),
                                      ca.jacobian(plant.f(xs, us), us)])
    return (np.asarray(M) for M in jac(x, plant.u0))


def _transmission_zeros(A, B, C):
    n, m = A.shape[0], B.shape[1]
    M = np.block([[A, B], [C, np.zeros((C.shape[0], m))]])
    N = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((C.shape[0], n + m))]])
    z = scipy.linalg.eigvals(M, N)
    return np.sort(z[np.isfinite(z)].real)


@pytest.mark.parametrize("case", ["minphase", "nonminphase"])
def test_steady_state_matches_table_II(case):
    plant = create_plant("quadruple_tank", case)
    # Table II's levels are measured on the laboratory process; eq. 1 agrees within 0.2 cm
    np.testing.assert_allclose(plant.x0, qt.TABLE_II[case]["h"], atol=0.2, rtol=0)
    np.testing.assert_allclose(np.asarray(plant.f(plant.x0, plant.u0)).ravel(), 0, atol=1e-12)


@pytest.mark.parametrize("case", ["minphase", "nonminphase"])
def test_time_constants_and_zeros_at_table_II(case):
    plant = create_plant("quadruple_tank", case)
    A, B = _linearization(plant, np.array(qt.TABLE_II[case]["h"]))
    np.testing.assert_allclose(-1 / np.diag(A), PAPER_T[case], atol=1.0)
    zeros = _transmission_zeros(A, B, np.eye(2, 4))
    assert zeros.size == 2
    # Johansson: the zeros solve (1 + s T3)(1 + s T4) = (1 - g1)(1 - g2) / (g1 g2)
    g1, g2 = qt.TABLE_II[case]["gamma"]
    T3, T4 = -1 / np.diag(A)[2:]
    eta = (1 - g1) * (1 - g2) / (g1 * g2)
    np.testing.assert_allclose(zeros, np.sort(np.roots([T3 * T4, T3 + T4, 1 - eta])), rtol=1e-9)
    if case == "minphase":
        assert np.all(zeros < 0)
    else:  # the right half-plane zero, Johansson's 0.013 1/s
        assert zeros[0] < 0 < zeros[1] and zeros[1] == pytest.approx(0.013, abs=0.0005)


def test_gamma_sum_moves_the_zero_across():
    for (g1, g2), rhp in (((0.7, 0.6), False), ((0.43, 0.34), True), ((0.55, 0.40), True)):
        plant = create_plant("quadruple_tank", "minphase", gamma1=g1, gamma2=g2)
        A, B = _linearization(plant, plant.x0)
        assert (np.max(_transmission_zeros(A, B, np.eye(2, 4))) > 0) == rhp == (g1 + g2 < 1)


def test_controllers_reach_the_levels():
    plant = create_plant("quadruple_tank", "minphase")
    run = simulate(plant, create_controller("nmpc", {"solver": "sqp"}), 0)
    assert classify(run, plant) == "success"
    plant = create_plant("quadruple_tank", "nonminphase")
    run = simulate(plant, create_controller("lqr"), 0)
    assert classify(run, plant) == "success"
    assert np.all(run.u >= 0) and np.all(run.u <= plant.u_max)


def test_outflow_is_finite_at_an_empty_tank():
    plant = create_plant("quadruple_tank")
    x = np.array([5.0, 5.0, -0.05, 1e-9])  # Euler took tank 3 below zero, tank 4 is empty
    d = np.asarray(plant.f(x, [0.0, 0.0])).ravel()
    J = np.asarray(plant.discretize().F_jac(x, [0.0, 0.0], np.zeros(4))[0])
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(J))
    assert np.all(np.abs(d[2:]) < 2e-4)  # they barely drain further (cm/s)


@pytest.mark.slow
def test_nmpc_with_a_long_horizon_handles_the_nonminimum_phase_case():
    plant = create_plant("quadruple_tank", "nonminphase")
    loop = ClosedLoop(plant, create_controller("nmpc", {"horizon": 80}))  # reset per seed
    for seed in range(3):
        run = loop.run(seed)
        assert classify(run, plant) == "success"
