"""The pieces of one CACC time step as CasADi MX expressions on a whole colony.

These mirror :mod:`nmpcbench.controllers.cacc.colony` and :mod:`~.propagation` (the numpy
reference) operation for operation, so the fused loop (:mod:`nmpcbench.controllers.cacc.fused`)
and the numpy loop agree to rounding. Layout: CasADi is column-major, so a numpy colony ``chi``
of shape (N, d) is the MX matrix (d, N) -- one ant per *column*. Costs J are rows (1, N), cost
terms (T, N).

Selections that numpy does by index (argmin, eq. 19's top ants) are one-hot masks here: the
lowest-index ant among those of minimal cost (``np.argmin``'s tie-break), picked with
``if_else`` (never by multiplying with 0, which would turn an infinite entry into NaN).
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

from nmpcbench.controllers.cacc.colony import Box


def _index_row(n_ants: int) -> ca.DM:
    return ca.DM(np.arange(n_ants, dtype=float)).T


def pick(M: ca.MX, hot: ca.MX) -> ca.MX:
    """Sum of the columns of ``M`` (r, N) where the row mask ``hot`` (1, N) is 1: (r, 1)."""
    return ca.sum2(ca.if_else(ca.repmat(hot, M.size1(), 1), M, 0))


def first_min(J: ca.MX, free: ca.MX | None = None) -> tuple[ca.MX, ca.MX]:
    """The minimum of the row ``J`` (1, N) over the ``free`` ants (mask, default all) and the
    one-hot row of the lowest-index ant attaining it (``np.argmin``'s tie-break)."""
    n_ants = J.size2()
    idx_row = _index_row(n_ants)
    Jf = J if free is None else ca.if_else(free, J, ca.inf)
    m = ca.mmin(Jf)
    hit = Jf == m if free is None else ca.logic_and(Jf == m, free)
    idx = ca.mmin(ca.if_else(hit, idx_row, ca.inf))
    return m, idx_row == idx


def box_apply(part: ca.MX, box: Box, rows: slice, u01: ca.MX | None) -> ca.MX:
    """``Box.apply`` on the block ``rows`` of the augmented state; ``part`` is (d, N)."""
    n_ants = part.size2()

    def col(v: np.ndarray) -> ca.DM:
        return ca.repmat(ca.DM(np.asarray(v, float)[rows]), 1, n_ants)

    lo, hi = col(box.lo), col(box.hi)
    if box.method == "clip" or (box.method == "resample" and u01 is None):
        return ca.fmin(ca.fmax(part, lo), hi)
    if box.method == "reflect":
        two_w = col(box._two_w)
        t = ca.fmod(part - lo, two_w)
        t = t + (t < 0) * two_w  # np.mod: the result takes the divisor's sign (exact: + 0)
        return col(box._top) - ca.fabs(t - col(box.width))
    bad = ca.logic_or(part < lo, part > hi)
    return ca.if_else(bad, lo + u01 * col(box.width), part)


def normalized_costs(
    terms: ca.MX, best_terms: ca.MX | None, weights: ca.MX
) -> tuple[ca.MX, ca.MX | None]:
    """Eq. 13 with eqs. 14-17 (``colony.normalized_costs``): J (1, N) of the ants and J of the
    best point so far (None without one). Ants with a non-finite term get J = inf; the worst
    value of each term is taken over the finite entries and the best point."""
    finite = ca.fabs(terms) < ca.inf
    clean = ca.if_else(finite, terms, 0)
    bad = ca.sum1(1 - finite) > 0
    worst = ca.vertcat(*[ca.mmax(clean[i, :]) for i in range(terms.size1())])
    if best_terms is not None:
        worst = ca.fmax(worst, best_terms)
    scale = weights / ca.if_else(worst > 0, worst, 1)
    J = ca.if_else(bad, ca.inf, ca.mtimes(scale.T, clean))
    return J, (None if best_terms is None else ca.dot(best_terms, scale))


def pheromone_width(part: ca.MX, J: ca.MX, best: ca.MX, J_best: ca.MX) -> ca.MX:
    """Eq. 18 (``colony.pheromone_width``): std (d, 1) of the pheromone around ``best``.

    Weights 1 / (J_j - J_min), ties with the best left out; the unweighted mean square
    deviation when every ant ties or J_best is not finite."""
    return width_from_weights(part, best, pheromone_weights(J, J_best), J_best)


def pheromone_weights(J: ca.MX, J_best: ca.MX) -> ca.MX:
    """The eq. 18 weights (1, N): 1 / (J_j - J_min), 0 for the ties with the best."""
    gap = J - J_best
    gap = ca.if_else(gap <= 1e-12 * ca.fmax(1, ca.fabs(J_best)), ca.inf, gap)
    return 1 / gap


def width_from_weights(part: ca.MX, best: ca.MX, w: ca.MX, J_best: ca.MX) -> ca.MX:
    """Eq. 18 from the weights ``w`` (1, N) of :func:`pheromone_weights`.

    The weights come in as their own expression (computed in another Function by the fused
    loop): folded into one expression, ``dev2 * (1 / gap)`` may be simplified into ``dev2 /
    gap``, which rounds differently from the numpy path."""
    n_ants = part.size2()
    dev2 = (part - ca.repmat(best, 1, n_ants)) ** 2
    total = ca.sum2(w)
    weighted = ca.mtimes(dev2, w.T) / total
    plain = ca.sum2(dev2) / n_ants
    ok = ca.logic_and(ca.fabs(J_best) < ca.inf, total != 0)
    return ca.sqrt(ca.if_else(ok, weighted, plain))


def top_mean(part: ca.MX, J: ca.MX, n_top: int) -> ca.MX:
    """Eq. 19 (``colony.top_mean``): the mean column of the ``n_top`` ants of lowest J,
    chosen by repeated masked minima (ties: lowest index first)."""
    n_ants = part.size2()
    if n_top >= n_ants:
        return ca.sum2(part) / n_ants
    taken = ca.MX.zeros(1, n_ants)
    for _ in range(n_top):
        _, hot = first_min(J, 1 - taken)
        taken = taken + hot
    return pick(part, taken) / n_top


def propagate_controls(U: ca.MX, V: ca.MX, u_dec: ca.MX, s: int, method: str) -> ca.MX:
    """The controls' random walk of :class:`~.propagation.Propagation` on ``U`` (T_c s, N)
    with the scaled steps ``V`` (T_c s, N) from ``u_dec`` (s, 1), time-major rows."""
    n_ants, n_rows = U.size2(), U.size1()
    anchor = ca.repmat(u_dec, 1, n_ants)
    if method == "eq7":  # element 0 re-anchored at u_hat(k-1), then + v
        return ca.vertcat(anchor + V[:s, :], U[s:, :] + V[s:, :])
    if method == "walk":  # eq. 10: u_hat(k-1) + the running sum of the steps
        rows, total = [], None
        for i in range(0, n_rows, s):
            total = V[i:i + s, :] if total is None else total + V[i:i + s, :]
            rows.append(anchor + total)
        return ca.vertcat(*rows)
    return ca.vertcat(U[s:, :], U[n_rows - s:, :]) + V  # shift, the last element repeated


def iteration_parts(name: str, n_ants: int, rows: slice, n_terms: int, box: Box,
                    floor: np.ndarray | None,
                    resample: bool) -> tuple[ca.Function, Callable, Callable]:
    """Functions of one iteration of N ants on the block ``rows`` (d dimensions) of the
    augmented state (``box``; ``floor``: eq. 18 floor per dimension, None: none; ``resample``:
    the box takes uniforms), built once and called by the fused loop's iteration Functions
    (MX: straight scalar SX code was ~6 % faster per step on the CSTR's colony but took gcc
    2-3 times as long, and grows with N d):

    - ``sample(best, sigma, Z[, u01]) -> part`` (d, N): the pheromone sample kept in the
      box (eq. 18 sampling);
    - ``score_first(part, terms, weights) -> (J, best, best_terms, sigma)``: rank the
      ants (eqs. 13-17), the argmin is the incumbent, eq. 18 width;
    - ``score_later(part, terms, best, best_terms, weights) -> (J, best, best_terms,
      sigma)``: the same against the incumbent.
    """
    d = rows.stop - rows.start
    floor_d = None if floor is None else ca.DM(floor[rows])

    def rank(part: ca.MX, terms: ca.MX, best_prev: ca.MX | None,
             terms_prev: ca.MX | None, w: ca.MX) -> list:
        J, J_best = normalized_costs(terms, terms_prev, w)  # eqs. 13-17
        J_min, hot = first_min(J)
        cand, cand_terms = pick(part, hot), pick(terms, hot)
        if best_prev is None:  # first iteration: the argmin is the incumbent
            best, best_terms, J_best = cand, cand_terms, J_min
        else:
            better = J_min < J_best
            best = ca.if_else(better, cand, best_prev)
            best_terms = ca.if_else(better, cand_terms, terms_prev)
            J_best = ca.if_else(better, J_min, J_best)
        return [J, best, best_terms, J_best, pheromone_weights(J, J_best)]

    part, terms = ca.MX.sym("part", d, n_ants), ca.MX.sym("terms", n_terms, n_ants)
    w = ca.MX.sym("weights", n_terms)
    best, terms_prev = ca.MX.sym("best", d), ca.MX.sym("best_terms", n_terms)
    outs = ["J", "best_out", "best_terms_out", "J_best", "eq18_weights"]
    rank_first = ca.Function(f"{name}_rank_first", [part, terms, w],
                             rank(part, terms, None, None, w),
                             ["part", "terms", "weights"], outs)
    rank_later = ca.Function(f"{name}_rank", [part, terms, best, terms_prev, w],
                             rank(part, terms, best, terms_prev, w),
                             ["part", "terms", "best", "best_terms", "weights"], outs)
    # eq. 18 in its own Function: the weights come in as a symbol (width_from_weights)
    w18, J_best = ca.MX.sym("eq18_weights", 1, n_ants), ca.MX.sym("J_best")
    sigma = width_from_weights(part, best, w18, J_best)
    if floor_d is not None:
        sigma = ca.fmax(sigma, floor_d)
    width = ca.Function(f"{name}_width", [part, best, w18, J_best], [sigma],
                        ["part", "best", "eq18_weights", "J_best"], ["sigma"])

    def score_first(part: ca.MX, terms: ca.MX, w: ca.MX) -> list:
        J, best, best_terms, J_best, w18 = rank_first(part, terms, w)
        return [J, best, best_terms, width(part, best, w18, J_best)]

    def score_later(part: ca.MX, terms: ca.MX, best_prev: ca.MX, terms_prev: ca.MX,
                    w: ca.MX) -> list:
        J, best, best_terms, J_best, w18 = rank_later(part, terms, best_prev, terms_prev, w)
        return [J, best, best_terms, width(part, best, w18, J_best)]

    sigma, Z = ca.MX.sym("sigma", d), ca.MX.sym("Z", d, n_ants)
    u01 = ca.MX.sym("u01", d, n_ants) if resample else None
    sampled = Z * ca.repmat(sigma, 1, n_ants) + ca.repmat(best, 1, n_ants)  # pheromone sample
    sampled = box_apply(sampled, box, rows, u01)
    u_in = [u01] if u01 is not None else []
    sample = ca.Function(f"{name}_sample", [best, sigma, Z, *u_in], [sampled],
                         ["best", "sigma", "Z", *(["u01"] if u01 is not None else [])],
                         ["part"])
    return sample, score_first, score_later
