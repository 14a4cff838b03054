"""How the plant's constraints enter the NMPC OCP (:mod:`.ocp`): which are simple bounds, stage
rows or terminal rows, with which slacks, and the exact L1 penalty of the slacks with a weight
per constraint. Small functions so that other OCP builders (e.g. a multi-stage one) build
the same rows and penalties."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from nmpcbench.core.constraints import Constraint, signal_expression
from nmpcbench.core.interfaces import Problem

if TYPE_CHECKING:
    from nmpcbench.controllers.nmpc.ocp import OcpSpec


def treatment(spec: OcpSpec, c: Constraint) -> str:
    """``"hard"`` or ``"soft"``: how constraint ``c`` enters (``spec.constraints``)."""
    if spec.constraints == "hard" or (spec.constraints == "as_declared" and c.kind == "hard"):
        return "hard"
    return "soft"


@dataclass(frozen=True)
class ConstraintSplit:
    """How the plant's constraints enter the OCP (module docstring).

    Attributes:
        simple: hard path constraints on a state: simple bounds on the x-parts of z_1..z_N.
        rows: the other path constraints: rows of every stage on ``(x_{i+1}, u_i)``.
        soft: the soft ones of ``rows`` (a slack each, per stage).
        terminal: terminal constraints: rows of the last stage on x_N.
        terminal_soft: the soft ones of ``terminal`` (a slack each, in every stage's w, fixed
            to 0 before the last stage so that the stage sizes stay equal).
    """

    simple: tuple[Constraint, ...] = ()
    rows: tuple[Constraint, ...] = ()
    soft: tuple[Constraint, ...] = ()
    terminal: tuple[Constraint, ...] = ()
    terminal_soft: tuple[Constraint, ...] = ()

    @property
    def slacks(self) -> tuple[Constraint, ...]:
        """The constraints with a slack, in the order of the slacks in each w_i."""
        return self.soft + self.terminal_soft

    def weights(self, default: float) -> np.ndarray:
        """The L1 penalty weight of each slack (a constraint's own, else ``default``)."""
        return np.array([default if c.weight is None else float(c.weight)
                         for c in self.slacks], float)


def split_constraints(problem: Problem, spec: OcpSpec) -> ConstraintSplit:
    """The plant's constraints sorted into the parts of :class:`ConstraintSplit`."""
    cons = () if spec.constraints == "none" else problem.plant.constraints
    path = [c for c in cons if not c.terminal]
    simple = tuple(c for c in path if c.on == "state" and treatment(spec, c) == "hard")
    rows = tuple(c for c in path if c not in simple)
    terminal = tuple(c for c in cons if c.terminal)
    return ConstraintSplit(
        simple=simple, rows=rows, soft=tuple(c for c in rows if treatment(spec, c) == "soft"),
        terminal=terminal,
        terminal_soft=tuple(c for c in terminal if treatment(spec, c) == "soft"))


def slack_penalty(spec: OcpSpec, split: ConstraintSplit, sigma: ca.SX) -> ca.SX:
    """The exact L1 penalty of the slacks ``sigma`` of one stage, ``sum_c rho_c sigma_c``, plus
    the small quadratic term ``constraint_weight_sq |sigma|^2`` (strict convexity)."""
    if all(c.weight is None for c in split.slacks):  # one weight for all (the default form)
        penalty = spec.constraint_weight * ca.sum1(sigma)
    else:
        penalty = ca.dot(ca.DM(split.weights(spec.constraint_weight)), sigma)
    return penalty + spec.constraint_weight_sq * ca.sumsqr(sigma)


def constraint_rows(plant, rows_c: list[Constraint], soft: list[Constraint], x_next, sigma,
          spec: OcpSpec, u=None) -> tuple[ca.SX, np.ndarray, np.ndarray]:
    """The constraint rows of a stage on the predicted state ``x_next`` (and the input ``u``
    that leads to it) and their bounds: ``(z - upper) / scale - sigma <= 0`` and ``(lower -
    z) / scale - sigma <= 0`` for a soft constraint, ``lower <= z <= upper`` for a hard one
    (finite sides only)."""
    if not rows_c:
        return ca.SX.zeros(0, 1), np.zeros(0), np.zeros(0)
    zc = signal_expression(plant, x_next, rows_c, u=u)
    rows, lo, hi = [], [], []
    for j, c in enumerate(rows_c):
        if c in soft:
            sj = sigma[soft.index(c)]
            for bound, sign in ((c.upper, 1.0), (c.lower, -1.0)):
                if np.isfinite(bound):
                    rows.append(sign * (zc[j] - bound) / c.scale - sj)
                    lo.append(-np.inf)
                    hi.append(0.0)
        else:
            rows.append(zc[j] / c.scale)
            lo.append(c.lower / c.scale)
            hi.append(c.upper / c.scale)
    return ca.vertcat(*rows), np.array(lo), np.array(hi)
