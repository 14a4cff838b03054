"""Small pieces shared by the sampling controllers (MPPI, PF-MPC): a whole batch per call."""

from __future__ import annotations

import numpy as np


def shift(plan: np.ndarray) -> np.ndarray:
    """A (Tp, s) plan advanced by one step; the last input is repeated."""
    return np.concatenate([plan[1:], plan[-1:]], axis=0)


def softmin_weights(J: np.ndarray, temperature: float) -> np.ndarray:
    """Normalized ``exp(-(J - min J) / temperature)`` (the MPPI / likelihood weights)."""
    w = np.exp(-(J - J.min()) / temperature)
    return w / w.sum()


def effective_sample_size(w: np.ndarray) -> float:
    """``1 / sum w^2`` of normalized weights: N for uniform weights, 1 for a single survivor."""
    return float(1.0 / np.dot(w, w))
