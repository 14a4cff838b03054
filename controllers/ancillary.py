"""An ancillary feedback law for the sampling controllers: the plant's LQR law, under which their
sampled input sequences are rolled out as corrections (Williams et al. 2018, "Robust sampling
based model predictive control with sparse objective information": MPPI with an ancillary
controller), so that on an open-loop unstable or lightly damped plant the sampled rollouts do
not diverge before the cost can tell them apart.

The law is designed once, at build, by :class:`nmpcbench.controllers.lqr.LQR`'s rule (its
unit-free weights and input-bound fit) for every distinct set point of the reference:
``u_j(x) = u_ss,j - K_j (x - x_ss,j)``. The rollout engine's stabilizer sees the state and the
previous input only, not the set point, so the rollouts run under the law of the first set
point, ``u_1(x)``, and the law of set point j is the correction

    c_j(x) = u_j(x) - u_1(x) = (u_ss,j - u_ss,1) + K_1 (x - x_ss,1) - K_j (x - x_ss,j),

which is constant in x where K_j = K_1 and nearly so elsewhere; :meth:`LqrLaw.corrections`
gives ``c_j`` at x_ss,j (the exact correction at the set point's steady state) along a
reference window: the "law sample" of the batch, the sequence that reproduces LQR at each set
point.

:func:`lqr_law` returns None (and the reason) where no LQR law exists: no steady state
reaches a set point, or the linearization is not stabilizable there.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from nmpcbench.controllers.paper import has_paper_row
from nmpcbench.core.errors import ConfigError, NmpcbenchError
from nmpcbench.core.interfaces import Problem
from nmpcbench.core.steady import operating_point


@dataclass(frozen=True)
class LqrLaw:
    """The LQR law of every set point (module docstring).

    Attributes:
        function: CasADi ``(x[n], u_prev[s]) -> u_1(x)[s]``, the first set point's law (the
            rollout engine's stabilizer).
        setpoints: the distinct set-point rows, in schedule order.
        offsets: ``offsets[j]`` = c_j at x_ss,j (input units, shape (s,)); zero for the first.
        gains: ``gains[j]`` = K_j (s, n).
    """

    function: ca.Function
    setpoints: tuple[tuple[float, ...], ...]
    offsets: np.ndarray
    gains: np.ndarray

    def corrections(self, r: np.ndarray) -> np.ndarray:
        """The correction of each row of a reference window ``r`` (T, n_c) -> (T, s): the
        offset of its set point (zero for a row that is none of them)."""
        r = np.atleast_2d(np.asarray(r, dtype=float))
        out = np.zeros((r.shape[0], self.offsets.shape[1]))
        for sp, c in zip(self.setpoints, self.offsets, strict=True):
            out[np.all(r == np.asarray(sp), axis=1)] = c
        return out

    def describe(self) -> dict:
        """JSON-friendly: the set points, gains and offsets."""
        return {"setpoints": [list(sp) for sp in self.setpoints],
                "K": self.gains.tolist(), "offsets": self.offsets.tolist()}


def lqr_law(problem: Problem, who: str) -> tuple[LqrLaw | None, str]:
    """The LQR law of ``problem``'s plant, or ``(None, reason)`` where it has none."""
    from nmpcbench.controllers.lqr import LQR  # (python-control: imported when used)

    plant = problem.plant
    lqr = LQR(LQR.Config(estimator="true"))
    rows: list[tuple[float, ...]] = []
    for row in plant.reference.values:
        if tuple(float(v) for v in row) not in rows:
            rows.append(tuple(float(v) for v in row))
    designs = []
    x_from = np.asarray(plant.x_hat0, dtype=float)
    try:
        for row in rows:
            r = np.asarray(row)
            x_ss = operating_point(plant, r, who)[0]
            designs.append(lqr.design(problem.model, r, x_from - x_ss))
            x_from = designs[-1][0]
    except NmpcbenchError as exc:
        return None, f"{who}: no LQR law ({exc})"
    x1, u1, K1 = designs[0]
    offsets = np.array([(u - u1) + K1 @ (x - x1) for x, u, _ in designs])
    x, u = ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.nu)
    function = ca.Function(f"{who}_lqr_law", [x, u], [ca.DM(u1) - ca.DM(K1) @ (x - ca.DM(x1))])
    gains = np.array([K for _, _, K in designs])
    return LqrLaw(function, tuple(rows), offsets, gains), ""


def resolve_feedback(feedback: str, problem: Problem, who: str) -> tuple[LqrLaw | None, str]:
    """The law a sampling controller's ``feedback`` option asks for, and what to record as
    ``feedback_used``: ``"lqr"`` always, ``"auto"`` on plants the paper's tables do not cover,
    ``"none"`` never. Where no law exists, ``"auto"`` runs without one (the reason recorded)
    and ``"lqr"`` is a ConfigError."""
    wants = feedback == "lqr" or (feedback == "auto"
                                  and not has_paper_row(problem.plant.problem_id))
    if not wants:
        return None, "none"
    law, why = lqr_law(problem, who)
    if law is not None:
        return law, "lqr"
    if feedback == "lqr":
        raise ConfigError(f"{why}; set feedback = 'none' (or 'auto')")
    return None, f"none ({why})"
