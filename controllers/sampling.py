"""Pieces shared by the sampling methods (MPPI, PF-MPC, the particle filter), a whole batch per
call: shifting plans, weighted means, softmin and log-weight normalization, the effective
sample size, weighted index draws, and the four classical resamplers.

Resamplers (Douc, Cappé and Moulines 2005; Hol, Schön and Gustafsson 2006): each takes the
normalized weights ``w`` (N,) and the caller's ``numpy.random.Generator`` and returns N
particle indices, ordered. Only that Generator is drawn from (never numpy's global state), so
results are reproducible on threaded workers too.

- ``systematic``: one uniform u, positions ``(u + i) / N``;
- ``stratified``: one uniform per stratum, positions ``(u_i + i) / N``;
- ``residual``: ``floor(N w_i)`` copies of particle i, the remaining ``N - sum floor(N w)``
  drawn multinomially from the residual weights ``N w_i - floor(N w_i)``;
- ``multinomial``: N independent draws from the weights (the sorted uniforms' positions).

Each position p is mapped to the first particle whose cumulative weight exceeds p (the last
cumulative weight is set to exactly 1 so rounding never runs past the end).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nmpcbench.core.errors import NmpcbenchError

Resampler = Callable[[np.random.Generator, np.ndarray], np.ndarray]


def shift(plan: np.ndarray, axis: int = 0, out: np.ndarray | None = None) -> np.ndarray:
    """A plan advanced by one step along ``axis`` (the time axis); the last input is repeated.

    ``plan`` is (Tp, s) for one sequence, or a batch such as (N, Tp, s) with ``axis=1``.
    ``out``: an array of ``plan``'s shape to write into (``plan`` itself shifts in place);
    a new array otherwise.
    """
    if out is None:
        out = np.empty_like(plan)
    lead = (slice(None),) * (axis % plan.ndim)
    out[(*lead, slice(0, -1))] = plan[(*lead, slice(1, None))]
    out[(*lead, slice(-1, None))] = plan[(*lead, slice(-1, None))]
    return out


def weighted_mean(w: np.ndarray, batch: np.ndarray) -> np.ndarray:
    """``sum_i w_i batch[i]`` over the first axis: the numbers of ``np.tensordot(w, batch,
    axes=1)`` (the same one ``dot``), without its axis bookkeeping."""
    N = w.size
    return np.dot(w.reshape(1, N), batch.reshape(N, -1)).reshape(batch.shape[1:])


def softmin_weights(J: np.ndarray, temperature: float, J_min: float | None = None) -> np.ndarray:
    """Normalized ``exp(-(J - min J) / temperature)`` (the MPPI / likelihood weights);
    ``J_min``: ``J.min()`` when the caller has it already."""
    w = np.exp(-(J - (J.min() if J_min is None else J_min)) / temperature)
    return w / w.sum()


def full_shape(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` broadcast to ``shape`` as a contiguous read-only array: an elementwise operand
    that numpy runs through at full speed (a broadcast short last axis is several times
    slower), with the same numbers."""
    out = np.ascontiguousarray(np.broadcast_to(a, shape))
    out.flags.writeable = False
    return out


def normalized_weights(logw: np.ndarray) -> np.ndarray:
    """Normalized ``exp(logw)``, computed as ``exp(logw - max logw)`` (no overflow)."""
    w = np.exp(logw - logw.max())
    return w / w.sum()


def effective_sample_size(w: np.ndarray) -> float:
    """``1 / sum w^2`` of normalized weights: N for uniform weights, 1 for a single survivor."""
    return float(1.0 / np.dot(w, w))


def weighted_indices(rng: np.random.Generator, w: np.ndarray, size: int) -> np.ndarray:
    """``size`` independent draws of indices with probabilities ``w`` (normalized weights):
    the numbers, and the draws from ``rng``, of ``rng.choice(w.size, size=size, p=w)``
    without its argument checks (inverse CDF of ``size`` uniforms, in draw order)."""
    cdf = np.cumsum(w)
    if np.isnan(cdf[-1]):
        raise NmpcbenchError(
            "weighted_indices: the weights contain NaN (a degenerate particle cloud); normalize "
            "finite log-weights first (sampling.normalized_weights)")
    cdf /= cdf[-1]
    return np.searchsorted(cdf, rng.random(size), side="right")


def _positions_to_indices(w: np.ndarray, positions: np.ndarray) -> np.ndarray:
    cumulative = np.cumsum(w)
    cumulative[-1] = 1.0
    return np.searchsorted(cumulative, positions, side="right")


def systematic(rng: np.random.Generator, w: np.ndarray) -> np.ndarray:
    """Systematic resampling: one uniform offset for N evenly spaced positions."""
    N = w.size
    return _positions_to_indices(w, (rng.random() + np.arange(N)) / N)


def stratified(rng: np.random.Generator, w: np.ndarray) -> np.ndarray:
    """Stratified resampling: one uniform position in each of N equal strata."""
    N = w.size
    return _positions_to_indices(w, (rng.random(N) + np.arange(N)) / N)


def multinomial(rng: np.random.Generator, w: np.ndarray) -> np.ndarray:
    """Multinomial resampling: N independent draws from the weights (indices sorted)."""
    return _positions_to_indices(w, np.sort(rng.random(w.size)))


def residual(rng: np.random.Generator, w: np.ndarray) -> np.ndarray:
    """Residual resampling: the integer parts of ``N w`` deterministically, the rest
    multinomially from the residuals (indices sorted)."""
    N = w.size
    copies = np.floor(N * w).astype(np.int64)
    kept = np.repeat(np.arange(N), copies)
    rest = N - kept.size
    if rest <= 0:  # (rounding of sum w slightly above 1 can only add copies, never lose any)
        return kept[:N]
    res = N * w - copies
    drawn = _positions_to_indices(res / res.sum(), np.sort(rng.random(rest)))
    return np.sort(np.concatenate([kept, drawn]))


RESAMPLERS: dict[str, Resampler] = {"systematic": systematic, "stratified": stratified,
                                    "residual": residual, "multinomial": multinomial}
