"""The moving-horizon estimator's NLP, built once by ``MHE.build``: one fixed-size problem for
every step of a run, the growing first windows included.

Window of N steps at step k: the states x_0..x_N stand for x(k-N)..x(k) (before the window is
full, for x(0)..x(N) with only slots 0..k in use), the inputs u_0..u_{N-1} for u(k-N)..u(k-1),
the measurements y_0..y_N for y(k-N)..y(k).

Decision variables (single shooting, whitened: every entry is a standard normal under the
model, so the cost reads in standard deviations and no weight needs a unit):

    z = (zeta[n], xi_0[r], ..., xi_{N-1}[r])
    x_0 = x_bar + S zeta,                     S S' = P  (the arrival covariance)
    x_{i+1} = F(x_i, u_i, 0) + L xi_i,        L L' = Q  (the discrete process-noise covariance)

    J(z) = 1/2 ( |zeta|^2 + sum_i |xi_i|^2 + sum_i mask_i |R^(-1/2) (y_i - h(x_i))|^2 )

which is ``|x_0 - x_bar|^2_{P^-1} + sum |w_i|^2_{Q^-1} + sum |v_i|^2_{R^-1}`` over 2 with
``w_i = L xi_i`` and ``v_i = y_i - h(x_i)``. Why this form and not the states with the noise
as gaps (multiple shooting):

- the model's process noise is additive (both integrators of :mod:`nmpcbench.core.model`), and
  often of low rank: ``L`` has only ``r = rank(Q)`` columns (CSTR and cart: 1 of 2 states;
  quadrotor with sigma_w = 0: none), so the problem has ``n + r N`` variables (12 on the
  CSTR for N = 10 against 32 variables and 22 equality constraints with multiple shooting) and
  a dense QP that small is what an active-set solver (qrqp) does fastest;
- zeta and xi are residuals themselves, so the Hessian is the identity plus the measurement
  terms: the Gauss-Newton Hessian ``J_res' J_res`` is positive definite whatever the data, and
  the exact one is indefinite only through the model's curvature times large residuals;
- ``S`` and ``L`` are factors, never inverses: a (near-)singular P or Q (a noise-free state,
  a filter that has converged) needs no regularization.

The price: the Jacobians of single shooting grow as N^2 (each state depends on all earlier
noises), so very long windows (hundreds of steps) build slowly; the memory check of
:mod:`nmpcbench.compute.limits` caps them.

Bounds (``state_bounds`` of the estimator): the plant's plausible box, scaled to
``x~ = (x - centre) / half-width`` in [-1, 1], either *soft* (the residuals get
``sqrt(rho) * distance outside [-1, 1]`` per state: an exterior quadratic penalty, no
constraint rows) or *hard* (``g`` holds x~_0..x~_N with bounds [-1, 1]); optionally the
normalized measurement noise ``R^(-1/2) v_i`` in ``g`` within ``+-v_bound``; the process noise
bound ``+-w_bound`` is a simple bound on xi. Without hard bounds ``g`` is empty: constraint
rows with infinite bounds are not free (they made a quadrotor solve ten times slower).
Slots not in use get mask 0 and infinite bounds; their xi, which then only move unobserved
states, are driven to 0 by their own cost.

Parameters ``p = (x_bar, vec S, vec Y, vec U, mask)`` (:class:`MheNlp` holds the offsets).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from nmpcbench.core.model import DiscreteModel


@dataclass(frozen=True, eq=False)
class MheNlp:
    """The NLP and what the estimator needs to fill and read it.

    Attributes:
        nlp: CasADi NLP dict (x = z, p, f, g).
        hess_gn: ``(z, p, lam_f, lam_g) -> lam_f J_res' J_res`` (Gauss-Newton Hessian).
        post: ``(z, p, e) -> (X, P_e)``: the states x_0..x_N (an (n, N + 1) matrix, physical
            units) and the Laplace covariance of the slot selected by the one-hot ``e``
            (N + 1): ``D_e (J'J)^-1 D_e'``, with J the Jacobian of the whitened residuals
            (the Gauss-Newton Hessian) and D_e that of the slot's state.
        N, n, m, s, r: window, states, outputs, inputs, process-noise rank.
        nz, ng: sizes of z and g.
        xi: slice of the xi part of z (``z[xi].reshape(N, r)``).
        p_xbar, p_S, p_Y, p_U, p_mask: slices of the parameter vector (S column-major,
            Y slot-major ``(N + 1, m)``, U slot-major ``(N, s)``).
        n_p: size of the parameter vector.
        g_slot: per slot, the indices of its rows in g (states, then noises).
        g_bound: the bound magnitude of a slot's rows (1 for states, v_bound for noises).
    """

    nlp: dict
    hess_gn: ca.Function
    post: ca.Function
    N: int
    n: int
    m: int
    s: int
    r: int
    nz: int
    ng: int
    xi: slice
    p_xbar: slice
    p_S: slice
    p_Y: slice
    p_U: slice
    p_mask: slice
    n_p: int
    g_slot: tuple[np.ndarray, ...]
    g_bound: np.ndarray


def noise_factor(Q: np.ndarray, rel_tol: float = 1e-12) -> np.ndarray:
    """``L`` (n, r) with ``L L' = Q`` on Q's range, r = the number of eigenvalues above
    ``rel_tol`` times the largest (0 for Q = 0)."""
    lam, V = np.linalg.eigh(0.5 * (Q + Q.T))
    top = lam.max(initial=0.0)
    keep = lam > rel_tol * top if top > 0 else np.zeros(lam.size, bool)
    return V[:, keep] * np.sqrt(lam[keep])


def build_mhe_nlp(model: DiscreteModel, N: int, L: np.ndarray, R_inv_half: np.ndarray,
                  x_min: np.ndarray, x_max: np.ndarray, *, box_weight: float | None,
                  hard_box: bool, v_bound: float | None) -> MheNlp:
    """The NLP of the module docstring.

    Args:
        model: the shared discrete model.
        N: window length in steps (>= 1).
        L: (n, r) process-noise factor (:func:`noise_factor`).
        R_inv_half: (m, m) inverse square root of the measurement-noise covariance.
        x_min, x_max: the plausible box.
        box_weight: rho of the soft state box (None: no soft box).
        hard_box: the box as constraints in g.
        v_bound: bound on the normalized measurement noise in g (None: none).
    """
    n, m, s = model.n, model.ny, model.nu
    r = L.shape[1]
    nz = n + r * N
    x_off = (x_max + x_min) / 2
    x_sc = (x_max - x_min) / 2

    z = ca.SX.sym("z", nz)
    x_bar, S = ca.SX.sym("x_bar", n), ca.SX.sym("S", n, n)
    Y, U, mask = ca.SX.sym("Y", m, N + 1), ca.SX.sym("U", s, N), ca.SX.sym("mask", N + 1)
    zeta = z[:n]
    xi = ca.reshape(z[n:], r, N) if r else None
    Lc, Rih = ca.DM(L), ca.DM(R_inv_half)
    w0, v0 = ca.DM.zeros(model.nw), ca.DM.zeros(m)

    x = x_bar + S @ zeta
    xs, xts, vs, meas, box = [], [], [], [], []
    for i in range(N + 1):
        xs.append(x)
        xt = (x - x_off) / x_sc
        xts.append(xt)
        v = Rih @ (Y[:, i] - model.H(x, v0))
        vs.append(v)
        meas.append(mask[i] * v)
        if box_weight is not None:  # sqrt(rho) times the distance outside [-1, 1]
            box.append(mask[i] * np.sqrt(box_weight) * (ca.fmax(0, xt - 1) - ca.fmax(0, -1 - xt)))
        if i < N:
            x = model.F(x, U[:, i], w0) + (Lc @ xi[:, i] if r else 0)
    res = ca.vertcat(zeta, *(([ca.vec(xi)]) if r else []), *meas, *box)
    X = ca.horzcat(*xs)
    rows = [(xts, 1.0)] if hard_box else []
    if v_bound is not None:
        rows.append((vs, float(v_bound)))
    g = ca.vertcat(*(ca.vertcat(*blk) for blk, _ in rows)) if rows else ca.SX(0, 1)
    g_slot: list[list[np.ndarray]] = [[] for _ in range(N + 1)]
    off = 0
    for blk, _ in rows:
        for i, e in enumerate(blk):
            g_slot[i].append(off + np.arange(e.numel()))
            off += e.numel()
    g_bound = np.concatenate([np.full(blk[0].numel(), b) for blk, b in rows] or [np.zeros(0)])
    p = ca.vertcat(x_bar, ca.vec(S), ca.vec(Y), ca.vec(U), mask)
    nlp = {"x": z, "p": p, "f": 0.5 * ca.sumsqr(res), "g": g}

    J = ca.jacobian(res, z)
    JtJ = J.T @ J
    lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
    hess_gn = ca.Function("mhe_hess_gn", [z, p, lam_f, lam_g], [lam_f * JtJ],
                          ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    parts = ca.Function("mhe_parts", [z, p],
                        [X, ca.densify(JtJ), ca.densify(ca.jacobian(ca.vec(X), z))])
    zm, pm, e = ca.MX.sym("z", nz), ca.MX.sym("p", p.numel()), ca.MX.sym("e", N + 1)
    Xm, H, D = parts(zm, pm)
    De = ca.kron(e.T, ca.DM.eye(n)) @ D  # (n, nz): the selected slot's rows
    P_e = De @ ca.solve(H, De.T, "ldl")  # H >= I (zeta and xi are residuals): ldl is safe
    post = ca.Function("mhe_post", [zm, pm, e], [Xm, 0.5 * (P_e + P_e.T)],
                       ["z", "p", "e"], ["X", "P"])

    o_S = n
    o_Y = o_S + n * n
    o_U = o_Y + m * (N + 1)
    o_M = o_U + s * N
    return MheNlp(
        nlp=nlp, hess_gn=hess_gn, post=post, N=N, n=n, m=m, s=s, r=r, nz=nz, ng=g.numel(),
        xi=slice(n, nz), p_xbar=slice(0, n), p_S=slice(o_S, o_Y), p_Y=slice(o_Y, o_U),
        p_U=slice(o_U, o_M), p_mask=slice(o_M, o_M + N + 1), n_p=o_M + N + 1,
        g_slot=tuple(np.concatenate(ix) if ix else np.zeros(0, int) for ix in g_slot),
        g_bound=g_bound,
    )
