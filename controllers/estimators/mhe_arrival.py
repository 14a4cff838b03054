"""The moving-horizon estimator's arrival cost and fallback: small compiled EKF steps.

When the window slides, the prior of its new start (x_bar, P) moves one step
(:func:`arrival_step`, the choices are in :mod:`.mhe`); when a solve fails, the estimate is the
EKF prediction (:func:`ekf_predict`). Both are CasADi Functions built once by ``MHE.build``
and called through buffers. The Cholesky factor of the new P and the warm start's whitened
start state are computed in the same call (symbolic formulas: n is small).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from nmpcbench.core.model import DiscreteModel


def sqrt_psd(P: np.ndarray) -> np.ndarray:
    """A square root S with S S' = P: the Cholesky factor, or (P only semidefinite) the
    eigenvalue square root with negative rounding errors cut to 0."""
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        lam, V = np.linalg.eigh(0.5 * (P + P.T))
        return V * np.sqrt(np.maximum(lam, 0.0))


def arrival_step(model: DiscreteModel, Q: np.ndarray, R: np.ndarray, mode: str,
                 scale: float) -> ca.Function:
    """``(x_lin, x_filt, x_next, P, u) -> (P+, x_bar+, S+, zeta)``: the arrival cost's step
    when the state x_lin (the window's estimate of it) leaves the window.

    P+ is the EKF's covariance step linearized at x_lin (correction in Joseph form, then the
    prediction with u); x_bar+ = F(x_filt, u, 0) (``mode = "filter"``: x_filt is the filtered
    estimate x_hat(k-N|k-N)) or x_next (``"smoothed"``); S+ = chol(scale P+) (NaN if P+ is
    not positive definite) and zeta = S+^-1 (x_next - x_bar+), the warm start.
    """
    n = model.n
    x, xf, xn = ca.SX.sym("x_lin", n), ca.SX.sym("x_filt", n), ca.SX.sym("x_next", n)
    P, u = ca.SX.sym("P", n, n), ca.SX.sym("u", model.nu)
    w0 = ca.DM.zeros(model.nw)
    C = model.H_jac(x)
    gain = ca.solve(C @ P @ C.T + R, C @ P).T
    I_GC = ca.DM.eye(n) - gain @ C
    A = model.F_jac(x, u, w0)[0]
    P_next = A @ (I_GC @ P @ I_GC.T + gain @ R @ gain.T) @ A.T + Q
    P_next = 0.5 * (P_next + P_next.T)
    x_bar = model.F(xf, u, w0) if mode == "filter" else xn
    S = cholesky(scale * P_next)
    return ca.Function("mhe_arrival", [x, xf, xn, P, u],
                       [P_next, x_bar, S, forward_solve(S, xn - x_bar)],
                       ["x_lin", "x_filt", "x_next", "P", "u"], ["P_next", "x_bar", "S", "zeta"])


def cholesky(A: ca.SX) -> ca.SX:
    """Lower Cholesky factor of a small symbolic matrix (NaN where A is not positive
    definite)."""
    n = A.shape[0]
    L = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = ca.sqrt(A[j, j] - sum((L[j][k] ** 2 for k in range(j)), ca.SX(0)))
        for i in range(j + 1, n):
            L[i][j] = (A[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    return ca.vertcat(*(ca.horzcat(*row) for row in L))


def forward_solve(L: ca.SX, b: ca.SX) -> ca.SX:
    """x with L x = b, L lower triangular (forward substitution)."""
    n = L.shape[0]
    x: list = []
    for i in range(n):
        x.append((b[i] - sum((L[i, k] * x[k] for k in range(i)), ca.SX(0))) / L[i, i])
    return ca.vertcat(*x)


def ekf_predict(model: DiscreteModel, Q: np.ndarray) -> ca.Function:
    """``(x, P, u) -> (F(x, u, 0), A P A' + Q)``: the EKF prediction (the fallback)."""
    n = model.n
    x, P, u = ca.SX.sym("x", n), ca.SX.sym("P", n, n), ca.SX.sym("u", model.nu)
    w0 = ca.DM.zeros(model.nw)
    A = model.F_jac(x, u, w0)[0]
    return ca.Function("mhe_predict", [x, P, u], [model.F(x, u, w0), A @ P @ A.T + Q])
