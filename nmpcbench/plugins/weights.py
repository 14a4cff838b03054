"""Unit-free cost weights -> physical weights, shared by the model-predictive controllers.

So that one set of numbers means the same on every plant, weights are given unit-free:

    Q_c = q_c / e_c^2      e_c: the plant's success band of controlled state c (the plausible
                           box's half-width where the plant gives none), in the state's unit
    R_j = r_j / du_j^2     du_j = u_max_j - u_min_j, the width of input j's range
    S_j = s_j / du_j^2     (effort)

With q = r = 1 a tracking error of one success band costs as much as an input move across the
whole input range.

Constraint penalties (:func:`constraint_weights`) are linear in the violation, each measured in
its constraint's ``scale`` (:mod:`nmpcbench.core.constraints`): ``q_con_c = weight / scale_c``,
so a predicted violation of one scale at one step costs ``weight``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import Plant


def per_component(value: Any, size: int, what: str, nonnegative: bool = True) -> np.ndarray:
    """A scalar or ``size`` finite (by default non-negative) numbers as a float vector."""
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        arr = np.full(size, arr.item())
    if arr.size != size or np.any(~np.isfinite(arr)) or (nonnegative and np.any(arr < 0)):
        sign = " >= 0" if nonnegative else ""
        raise ConfigError(f"{what} needs 1 or {size} finite values{sign}, got {arr.tolist()}")
    return arr


def error_scale(plant: Plant) -> np.ndarray:
    """e_c per controlled state (state units)."""
    idx = list(plant.reference.indices)
    half_box = (plant.x_max[idx] - plant.x_min[idx]) / 2
    band = np.asarray(plant.success_band, dtype=float)
    return np.where(np.isfinite(band), band, half_box)


def physical_weights(plant: Plant, q: Any, r: Any, s: Any = 0.0,
                     who: str = "controller") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Diagonal (Q, R, S) in physical units from unit-free (q, r, s)."""
    nc, ns = len(plant.reference.indices), plant.nu
    du = plant.u_max - plant.u_min
    if np.any(du <= 0):
        raise ConfigError(f"{who}: every input needs u_max > u_min to normalize weights")
    e = error_scale(plant)
    return (per_component(q, nc, f"{who}: q") / e**2, per_component(r, ns, f"{who}: r") / du**2,
            per_component(s, ns, f"{who}: effort") / du**2)


def constraint_weights(plant: Plant, weight: float) -> np.ndarray | None:
    """Per-constraint weights ``weight_c / scale_c`` of the rollout's constraint term (physical
    1/unit; ``weight_c`` the constraint's own weight where it has one, else ``weight``), or
    None when the plant declares no constraints."""
    if not plant.constraints:
        return None
    w = np.array([float(weight) if c.weight is None else float(c.weight)
                  for c in plant.constraints], dtype=float)
    return w / np.array([c.scale for c in plant.constraints], dtype=float)
