"""CACC's inner loop (step 2 of the algorithm, eqs. 11-19) behind one protocol, two ways.

:class:`InnerLoop` is what ``CACC.step`` calls once per time step; the controller chooses the
implementation once, at build (``Config.inner_loop``):

- :class:`NumpyLoop` (``"numpy"``, the reference): a Python loop over the l_max iterations,
  numpy on whole arrays (``colony.py``) around one rollout call each;
- :class:`nmpcbench.controllers.cacc.fused.FusedLoop` (``"fused"``, the default): all
  iterations in one compiled CasADi call, the propagation from the previous step included.

Both draw the step's random numbers in the same order (:meth:`InnerLoop.draw`: the pheromone
normals Z (l_max, N, D), the uniforms of ``bounds="resample"``, the prediction-noise samples;
then :meth:`InnerLoop.propagate`'s, :mod:`~.propagation`), so they follow one random stream
and differ by rounding only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.compute.rollout import Rollout
from nmpcbench.controllers.cacc.colony import Box, normalized_costs, pheromone_width, top_mean
from nmpcbench.controllers.cacc.config import Settings
from nmpcbench.controllers.cacc.propagation import Propagation


@dataclass(frozen=True)
class LoopResult:
    """What one inner loop found.

    Attributes:
        chi_hat: (D,) eq. 19's output (or the best point, ``output="best"``): the estimated
            state (first nx entries) and the control sequence (flat, time-major).
        best: (D,) the best point of the step (carried to the next with ``carry_best``).
        J_min: the minimum J of the last iteration.
    """

    chi_hat: np.ndarray
    best: np.ndarray
    J_min: float


@dataclass(frozen=True)
class LoopSpec:
    """What an inner loop is built from (the controller assembles it once, at build).

    Attributes:
        rollout: the controller's rollout engine (batch N, horizon T_p).
        box: the augmented-state box and bounds method.
        st: resolved settings.
        nx: state dimensions in the augmented state (0 in control-only mode).
        sequential: ``coupling="sequential"`` with a state block.
        floor: eq. 18 floor per dimension (D,) (zeros: none).
        weights: eq. 13 weights in the order of the rollout's TERMS: the first five, or all
            six with the constraint term (the loop ranks by as many terms as it gets weights).
        q_prior: (n,) arrival-cost weights.
        path: evaluation path.
        q_con: (n_con,) weights of the constraint term per constraint (None: no constraints).
    """

    rollout: Rollout
    box: Box
    st: Settings
    nx: int
    sequential: bool
    floor: np.ndarray
    weights: np.ndarray
    q_prior: np.ndarray
    path: str
    q_con: np.ndarray | None = None


class InnerLoop(Protocol):
    """The l_max iterations of one CACC time step on the colony.

    Attributes:
        path: evaluation path actually used (``"compiled"`` or ``"interpreted"``).
        chi: (N, D) the colony: the controller writes the initial colony here at k = 0,
            :meth:`propagate` moves it at later steps, :meth:`search` leaves the final colony
            in it.
        x_prior: (n,) centre of the arrival-cost term (written by the controller at k = 0,
            by the propagation later).
    """

    path: str
    chi: np.ndarray
    x_prior: np.ndarray

    def draw(self, rng: np.random.Generator) -> None:
        """Draw this step's random numbers (see the module docstring for the order)."""
        ...

    def propagate(self, rng: np.random.Generator, u_dec: np.ndarray, u_applied: np.ndarray,
                  x_hat: np.ndarray, carried: np.ndarray | None) -> None:
        """Move the colony to this step (every step after the first, after :meth:`draw`;
        :mod:`~.propagation`): ``u_dec``/``u_applied`` = the decision and the input of k-1
        (the ``u_prev``/``ua_prev`` of the following :meth:`search`), ``x_hat`` = x_hat(k-1),
        ``carried`` = the previous best point (None: not carried). Draws its random numbers
        now; the fused loop computes the propagation within the following :meth:`search`."""
        ...

    def search(self, y: np.ndarray, u_prev: np.ndarray, ua_prev: np.ndarray, r: np.ndarray,
               carried: bool) -> LoopResult:
        """Run the iterations. ``y``: the measurement (or the state in control-only mode);
        ``u_prev``/``ua_prev``: the decision and the input applied before the horizon;
        ``r``: the reference over the horizon; ``carried``: ant 0 is the previous best point
        (the incumbent from the start)."""
        ...


class NumpyLoop:
    """The reference inner loop: numpy on whole arrays, one rollout call per iteration,
    built from a :class:`LoopSpec`."""

    def __init__(self, spec: LoopSpec) -> None:
        rollout, box, st, nx, sequential = (spec.rollout, spec.box, spec.st, spec.nx,
                                            spec.sequential)
        floor, weights, q_prior, path, q_con = (spec.floor, spec.weights, spec.q_prior,
                                                spec.path, spec.q_con)
        self.st, self.box, self.nx, self.sequential = st, box, nx, sequential
        self.n_ants, self.L, self.D = st.N, st.l_max, nx + st.T_c * rollout.model.nu
        # input i of the horizon is the ant's input min(i, T_c - 1) (held after T_c)
        self._hold = np.minimum(np.arange(rollout.Tp), st.T_c - 1)
        self.floor, self.weights = floor, weights
        self.n_terms = weights.size
        self.noise, self.resample = rollout.noise, st.bounds == "resample"
        self.ro = rollout.bind(path)
        self.path = self.ro.path
        self.ro.q_prior[...] = q_prior
        if self.ro.q_con is not None and q_con is not None:
            self.ro.q_con[...] = q_con
        self.q_prior = q_prior
        self.x_prior = self.ro.x_prior
        self.chi = np.zeros((self.n_ants, self.D))
        if sequential:  # expected measurements of the state block
            self.meas = Buffered(rollout.model.H_map(self.n_ants), path)
            self._est_terms = np.zeros((self.n_ants, 2))
        self._noise_model = rollout.model.plant.process_noise
        self.propagation = Propagation(rollout.model, st, nx, self.chi, self.x_prior, box, path)
        self.Z = np.zeros((self.L, self.n_ants, self.D))
        self.u01: np.ndarray | None = None
        self.W: np.ndarray | None = None

    def draw(self, rng: np.random.Generator) -> None:
        L, n_ants, D = self.L, self.n_ants, self.D
        self.Z = rng.standard_normal((L, n_ants, D))
        self.u01 = rng.random((L, n_ants, D)) if self.resample else None
        self.W = (self._noise_model.sample(rng, (L, n_ants, self.st.T_p)) if self.noise
                  else None)

    def propagate(self, rng: np.random.Generator, u_dec: np.ndarray, u_applied: np.ndarray,
                  x_hat: np.ndarray, carried: np.ndarray | None) -> None:
        self.propagation(rng, u_dec, u_applied, x_hat, carried)

    def search(self, y: np.ndarray, u_prev: np.ndarray, ua_prev: np.ndarray, r: np.ndarray,
               carried: bool) -> LoopResult:
        ro, nx = self.ro, self.nx
        if nx:  # the measurement (control-only mode passes the state, written to x0)
            ro.y[...] = y
        ro.u_prev[...] = u_prev
        ro.ua_prev[...] = ua_prev
        ro.r[...] = r
        if self.sequential:  # the state block with the estimation terms, then the controls
            xs, us = slice(0, nx), slice(nx, self.D)
            J_x, best_x = self._search(xs, self._estimation_terms, self.weights[:2], carried)
            x_hat = self._output(xs, J_x, best_x)
            ro.x0[...] = x_hat
            J, best_u = self._search(us, lambda c, it: self._rollout_terms(c, it)[:, 2:],
                                     self.weights[2:], carried)
            return LoopResult(np.concatenate([x_hat, self._output(us, J, best_u)]),
                              np.concatenate([best_x, best_u]), float(np.min(J)))
        if nx == 0:  # control-only: every ant predicts from the given state
            ro.x0[...] = y
        full = slice(0, self.D)
        J, best = self._search(full, self._rollout_terms, self.weights, carried)
        return LoopResult(self._output(full, J, best), best, float(np.min(J)))

    def _rollout_terms(self, chi: np.ndarray, it: int) -> np.ndarray:
        """Raw cost terms (N, n_terms) of the colony ``chi`` (N, D) at iteration ``it``."""
        ro, nx, n_ants = self.ro, self.nx, self.n_ants
        if ro.x0.ndim == 2:
            ro.x0[...] = chi[:, :nx]
        if self.st.T_c == ro.rollout.Tp:
            ro.U.reshape(n_ants, -1)[...] = chi[:, nx:]
        else:
            ro.U[...] = chi[:, nx:].reshape(n_ants, self.st.T_c, -1)[:, self._hold]
        if self.W is not None and ro.W is not None:
            ro.W[...] = self.W[it]
        ro()
        return ro.terms[:, :self.n_terms]

    def _search(self, block: slice, evaluate: Callable[[np.ndarray, int], np.ndarray],
                weights: np.ndarray, carried: bool) -> tuple[np.ndarray, np.ndarray]:
        """The inner loop on ``chi[:, block]`` (all ants, a block of dimensions).

        ``evaluate(chi, it)`` returns the raw cost terms (N, len(weights)) of the colony ``chi``
        (N, D). With ``carried``, ant 0 is the previous step's best point (propagated) and is
        the incumbent from the start. Returns the last iteration's J (N,) and the best point of
        the block.
        """
        chi, box, Z, u01 = self.chi, self.box, self.Z, self.u01
        part, floor = chi[:, block], self.floor[block]
        best = best_terms = None
        J_best, sigma, floored = np.inf, floor, bool(np.any(floor > 0))
        J = np.empty(0)
        for it in range(self.L):
            if it > 0:  # ants sample the Gaussian pheromone around the best point
                np.multiply(Z[it][:, block], sigma, out=part)
                part += best
                box.apply(part, None if u01 is None else u01[it][:, block], block)
            terms = evaluate(chi, it)
            if it == 0 and carried:
                best, best_terms = part[0].copy(), terms[0].copy()
            J, J_best = normalized_costs(terms, best_terms, weights)  # eqs. 13-17
            j = int(np.argmin(J))
            if J[j] < J_best or best is None:
                best, best_terms, J_best = part[j].copy(), terms[j].copy(), J[j]
            sigma = pheromone_width(part, J, best, J_best)  # eq. 18
            if floored:
                np.maximum(sigma, floor, out=sigma)
        return J, best

    def _output(self, block: slice, J: np.ndarray, best: np.ndarray) -> np.ndarray:
        """Eq. 19 on a block (or the best point, with ``output = "best"``)."""
        if self.st.output == "best":
            return best.copy()
        return top_mean(self.chi[:, block], J, self.st.N_t)

    def _estimation_terms(self, chi: np.ndarray, it: int) -> np.ndarray:
        """Raw innovation (eq. 14) and arrival-cost terms of the state block, (N, 2)."""
        x = chi[:, :self.nx]
        self.meas.inputs[0][...] = x
        self.meas()
        out = self._est_terms
        out[:, 0] = np.square(self.ro.y - self.meas.outputs[0]).sum(axis=1)
        out[:, 1] = np.square(x - self.ro.x_prior) @ self.q_prior
        return out
