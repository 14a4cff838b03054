"""The custom-objective pieces of the NMPC OCP (:mod:`.ocp`), callable by other OCP builders."""

from __future__ import annotations

import casadi as ca

from nmpcbench.core.interfaces import Problem
from nmpcbench.core.objective import Objective


def objective_stage(objective: Objective, problem: Problem, x_next: ca.SX, u: ca.SX,
                    u_prev: ca.SX, ref: ca.SX) -> ca.SX:
    """A custom objective's stage cost ``l(x_{i+1}, u_i, u_i - u_{i-1}, r_{i+1}, p)`` in
    physical units (:mod:`nmpcbench.core.objective`)."""
    return objective.stage_cost(problem.plant, x_next, u, u - u_prev, ref,
                                tuple(problem.controlled))
