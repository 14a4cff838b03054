"""The numpy part of one CACC iteration, on whole arrays: bounds, costs, eq. 18, eq. 19.

The colony is an array ``chi`` of shape (N, D): one ant per row, D = (states) + T_p * s
(controls, time-major: u(k), u(k+1), ... each with its s components). Each function is a
handful of numpy calls, none loops over ants.
"""

from __future__ import annotations

import numpy as np


class Box:
    """Bounds of the augmented state space and the chosen way of staying inside them."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, method: str) -> None:
        self.lo, self.hi, self.method = np.asarray(lo, float), np.asarray(hi, float), method
        self.width = self.hi - self.lo
        self._two_w = np.where(self.width > 0, 2 * self.width, 1.0)
        self._top = self.lo + self.width

    def apply(self, chi: np.ndarray, u01: np.ndarray | None = None,
              block: slice = slice(None)) -> None:
        """Bring every component of ``chi`` (N, D) into the box, in place.

        ``block``: the dimensions ``chi`` holds (its columns), default all.
        ``u01``: uniform [0, 1) numbers of chi's shape, needed by ``"resample"`` (without them
        it clips).
        """
        lo, hi = self.lo[block], self.hi[block]
        if self.method == "clip" or (self.method == "resample" and u01 is None):
            np.clip(chi, lo, hi, out=chi)
        elif self.method == "reflect":
            # fold the line onto [lo, lo + 2w) and mirror the upper half: lo + w - |t - w|
            t = np.mod(chi - lo, self._two_w[block])
            np.subtract(t, self.width[block], out=t)
            np.abs(t, out=t)
            np.subtract(self._top[block], t, out=chi)
        else:
            bad = (chi < lo) | (chi > hi)
            np.copyto(chi, lo + u01 * self.width[block], where=bad)

    def uniform(self, u01: np.ndarray) -> np.ndarray:
        """Uniform points in the box from uniform [0, 1) numbers of shape (N, D)."""
        return self.lo + u01 * self.width


def normalized_costs(
    terms: np.ndarray, best_terms: np.ndarray | None, weights: np.ndarray
) -> tuple[np.ndarray, float]:
    """Eq. 13 with eqs. 14-17: each term divided by its worst value over the ants.

    The best point found so far (``best_terms``, its raw terms) takes part in the maximum and
    is scored under the same normalization, so it stays comparable to the new ants. A term
    that is zero for every ant contributes nothing. An ant whose prediction blew up (a
    non-finite term, e.g. explicit Euler on a runaway CSTR) gets J = inf: it never ranks and
    has zero weight in eq. 18; the maxima are taken over the finite ants.

    Returns:
        J (N,) of the ants and J of the best point so far (inf if there is none).
    """
    bad = None
    if not np.isfinite(terms.sum()):  # one reduction in the common, all-finite case
        finite = np.isfinite(terms)
        bad = ~finite.all(axis=1)
        terms = np.where(finite, terms, 0.0)
    worst = terms.max(axis=0)
    if best_terms is not None:
        worst = np.maximum(worst, best_terms)
    scale = weights / np.where(worst > 0, worst, 1.0)
    J = terms @ scale
    if bad is not None:
        J[bad] = np.inf
    return J, (float(best_terms @ scale) if best_terms is not None else np.inf)


def pheromone_width(
    chi: np.ndarray, J: np.ndarray, best: np.ndarray, J_best: float
) -> np.ndarray:
    """Eq. 18: per-dimension std of the Gaussian pheromone around the best point.

    Weights 1 / (J_j - J_min). Ants whose cost equals J_min (the best ant itself, ties) would
    get an infinite weight; they sit at (or tie with) the best point and are left out. If every
    ant ties, the unweighted mean square deviation from the best point is used instead.
    """
    dev2 = chi - best
    np.square(dev2, out=dev2)
    if not np.isfinite(J_best):
        return np.sqrt(dev2.mean(axis=0))
    gap = J - J_best
    gap[gap <= 1e-12 * max(1.0, abs(J_best))] = np.inf  # weight 1/inf = 0: left out
    w = 1.0 / gap
    total = w.sum()
    if total == 0.0:
        return np.sqrt(dev2.mean(axis=0))
    out = w @ dev2
    out /= total
    return np.sqrt(out, out=out)


def top_mean(chi: np.ndarray, J: np.ndarray, n_top: int) -> np.ndarray:
    """Eq. 19: the mean position of the ``n_top`` ants of lowest cost."""
    if n_top >= J.size:
        return chi.mean(axis=0)
    idx = np.argpartition(J, n_top - 1)[:n_top]
    return chi[idx].mean(axis=0)
