"""Steady states of a plant: the operating point of a set point, and the steady-state input of
every plateau of a reference.

- :func:`operating_point`: the steady state (x_ss, u_ss) with the controlled states at a set
  point, ``min |x_c - r|^2 + eps |u - u0|^2  s.t.  f(x, u) = 0,  u_min <= u <= u_max`` (IPOPT,
  states and inputs scaled by the plausible box and the input range; eps = 1e-8 picks the input
  nearest u0 where several steady states qualify). The controllers use it (LQR's operating
  point, the ``steady`` baseline), and the metrics use it for the effort as a deviation.
- :class:`SteadyInputs`: ``u_ss`` of each distinct set point of a plant's reference, solved once
  (one IPOPT solve per set point, never per step); a set point no steady state reaches has
  NaN inputs and the reason, instead of an exception.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from nmpcbench.core.errors import NmpcbenchError
from nmpcbench.core.model import Plant


def operating_point(plant: Plant, r: np.ndarray, who: str = "controller") -> tuple[
        np.ndarray, np.ndarray]:
    """Steady state (x_ss, u_ss) with the controlled states at ``r`` (plant units).

    Raises an :class:`NmpcbenchError` naming ``who`` when no steady state within the input
    bounds and the plausible box reaches ``r``.
    """
    n, s = plant.n, plant.nu
    r = np.asarray(r, dtype=float).reshape(-1)
    idx = list(plant.reference.indices)
    x, u = ca.SX.sym("x", n), ca.SX.sym("u", s)
    xs = (plant.x_max - plant.x_min) / 2
    us = np.maximum((plant.u_max - plant.u_min) / 2, 1e-12)
    err = (x[idx] - r) / xs[idx]
    nlp = {"x": ca.vertcat(x, u), "f": ca.sumsqr(err) + 1e-8 * ca.sumsqr((u - plant.u0) / us),
           "g": plant.f(x, u) / xs}
    solver = ca.nlpsol("operating_point", "ipopt", nlp, {
        "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12}, "print_time": False})
    x_guess = plant.x0.copy()
    x_guess[idx] = r
    sol = solver(x0=np.concatenate([x_guess, plant.u0]), lbg=0, ubg=0,
                 lbx=np.concatenate([plant.x_min, plant.u_min]),
                 ubx=np.concatenate([plant.x_max, plant.u_max]))
    z = np.asarray(sol["x"]).ravel()
    if not solver.stats()["success"] or np.max(np.abs(z[idx] - r)) > 1e-6 * (1 + np.abs(r)).max():
        raise NmpcbenchError(
            f"{who}: no steady state of {plant.name} reaches the set point {r.tolist()} within "
            f"the input bounds ({solver.stats()['return_status']}); change the set point or "
            "widen u_min/u_max"
        )
    return z[:n], z[n:]


@dataclass(frozen=True)
class SteadyInputs:
    """The model's steady-state input of every distinct set point of a reference.

    Attributes:
        setpoints: the distinct set-point rows (controlled-state units), in schedule order.
        inputs: ``inputs[i]`` is u_ss of ``setpoints[i]`` (input units, shape (s,)); all NaN
            where no steady state reaches that set point.
        reasons: per set point, ``""`` or why its u_ss is NaN (the solver's message).
    """

    setpoints: tuple[tuple[float, ...], ...]
    inputs: tuple[tuple[float, ...], ...]
    reasons: tuple[str, ...]

    @classmethod
    def of(cls, plant: Plant) -> SteadyInputs:
        """Solve u_ss once per distinct set point of ``plant.reference``."""
        rows: list[tuple[float, ...]] = []
        for row in plant.reference.values:
            if tuple(row) not in rows:
                rows.append(tuple(float(v) for v in row))
        inputs, reasons = [], []
        for row in rows:
            try:
                u = operating_point(plant, np.asarray(row), "effort (steady-state input)")[1]
                inputs.append(tuple(float(v) for v in u))
                reasons.append("")
            except NmpcbenchError as exc:
                inputs.append((float("nan"),) * plant.nu)
                reasons.append(str(exc))
        return cls(tuple(rows), tuple(inputs), tuple(reasons))

    def along(self, r: np.ndarray) -> np.ndarray:
        """u_ss at every sample of a reference trajectory ``r`` (K, n_c) -> (K, s); a row that
        is none of the set points (cannot happen for the plant's own reference) gets NaN."""
        r = np.atleast_2d(np.asarray(r, dtype=float))
        s = len(self.inputs[0]) if self.inputs else 0
        out = np.full((r.shape[0], s), np.nan)
        table = np.asarray(self.inputs, dtype=float).reshape(len(self.inputs), s)
        for sp, u in zip(self.setpoints, table, strict=True):
            out[np.all(r == np.asarray(sp), axis=1)] = u
        return out

    def describe(self) -> dict:
        """JSON-friendly: one entry per set point (its u_ss, or null and the reason)."""
        return {"u_ss": [{"r": list(sp), "u": None if rs else list(u), "reason": rs}
                         for sp, u, rs in zip(self.setpoints, self.inputs, self.reasons,
                                              strict=True)]}
