"""A solver bound to its buffers, and the exact-Hessian SQP that continues it: one solve of
:class:`nmpcbench.controllers.nmpc.chain.SolverChain` (its module docstring, step 2).

:class:`Bound` evaluates an NLP solver (:class:`~nmpcbench.controllers.nmpc.solvers.NlpSolver`)
in place on preallocated buffers and says whether its result is accepted: the solver's own
status, a finite solution, or a stalled SQP at a primal-feasible point. The index constants
name nlpsol's inputs and outputs in their order.
"""

from __future__ import annotations

import math

import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.controllers.nmpc.solvers import NlpSolver

#: nlpsol's inputs, in their order
X0, P, LBX, UBX, LBG, UBG, LAM_X0, LAM_G0 = range(8)
#: nlpsol's outputs, in their order
X, F, G, LAM_X, LAM_G = range(5)


def flat(arrays: list[np.ndarray]) -> list[np.ndarray]:
    """Flat views of a Buffered's vector buffers (they are (1, n) arrays)."""
    return [a.reshape(-1) for a in arrays]


def finite(x: np.ndarray, zeros: np.ndarray) -> bool:
    """Is every entry of ``x`` finite? ``x . zeros`` is NaN exactly where an entry is inf or
    NaN (and 0 otherwise: no overflow), one BLAS call where ``np.isfinite(x).all()`` costs a
    few numpy dispatches (7 % of the CSTR's step, measured). Only checked after a solver
    reported success; where ``x`` has an inf there (never seen), numpy warns of an invalid
    value in ``dot``."""
    return not math.isnan(x.dot(zeros))


class Bound:
    """A solver bound to its buffers, and optionally the solver that continues from its
    unconverged iterate.

    ``solver`` may be a pair ``(first, then)``: where ``first`` fails with a finite iterate
    (the Gauss-Newton SQP at its iteration limit), ``then`` (the exact-Hessian SQP) starts
    from that iterate and its multipliers, with the same bounds and parameters; its result,
    where accepted, replaces ``first``'s in ``out`` (module docstring, step 2).
    """

    def __init__(self, solver: NlpSolver | tuple[NlpSolver, NlpSolver]) -> None:
        first, then = solver if isinstance(solver, tuple) else (solver, None)
        self.solver = first
        self.buffered = Buffered(first.fn, "interpreted")
        self.inp = flat(self.buffered.inputs)
        self.out = flat(self.buffered.outputs)
        self._zeros = np.zeros(self.out[X].size)  # for finite
        #: check that an accepted solution is finite (False: the caller does, as the fused
        #: commit of a screening solve, bookkeeping.Commit's ``finite``)
        self.check_finite = True
        self.then = None if then is None else Bound(then)
        self.reset()

    def reset(self) -> None:
        """A new episode: the counters of continued solves back to zero."""
        #: solves that ``then`` continued, and those of them it finished (accepted), since
        #: the last reset (the episode's)
        self.n_continued = self.n_continued_ok = 0

    def run(self) -> tuple[bool, str, int]:
        """Evaluate in place, continued by ``then`` where given and needed; (accepted,
        status, iterations of both)."""
        ok, status, iters = self._evaluate()
        then = self.then
        if ok or then is None or status.startswith("exception"):
            return ok, status, iters
        out = self.out
        if not (np.isfinite(out[X]).all() and np.isfinite(out[LAM_G]).all()):
            return ok, status, iters
        self.n_continued += 1
        for i in (P, LBX, UBX, LBG, UBG):
            np.copyto(then.inp[i], self.inp[i])
        np.copyto(then.inp[X0], out[X])
        np.copyto(then.inp[LAM_X0], out[LAM_X])
        np.copyto(then.inp[LAM_G0], out[LAM_G])
        ok, status, more = then._evaluate()
        if ok:
            self.n_continued_ok += 1
            for i in (X, F, G, LAM_X, LAM_G):
                np.copyto(out[i], then.out[i])
        return ok, status, max(iters, 0) + max(more, 0)

    def _evaluate(self) -> tuple[bool, str, int]:
        """Evaluate ``solver`` in place; (accepted, status, iterations)."""
        try:
            self.buffered()
        except RuntimeError as exc:  # CasADi raises on evaluation errors (NaN in the model)
            if self.solver.raises_on_failure and "process failed" in str(exc):
                status, iters = self._status()  # error_on_fail: the solver's own failure
                return self._stalled_ok(status), status, iters
            return False, f"exception: {str(exc).splitlines()[0][:80]}", -1
        if self.solver.raises_on_failure:  # it returned: it succeeded
            return self._finite(), "Solve_Succeeded", -1
        try:
            stats = self.buffered.stats()
        except RuntimeError:  # CasADi could not name the return status
            return False, "unknown (no stats)", -1
        status = str(stats.get("return_status", "unknown"))
        ok = ((self.solver.accepted(stats) and self._finite())
              or self._stalled_ok(status))
        return ok, status, int(stats.get("iter_count", -1))

    def _finite(self) -> bool:
        return not self.check_finite or finite(self.out[X], self._zeros)

    def _stalled_ok(self, status: str) -> bool:
        """A stalled SQP at a primal-feasible, finite point (see ``NlpSolver.stall_tol``)."""
        tol = self.solver.stall_tol
        if tol is None or status != "Search_Direction_Becomes_Too_Small":
            return False
        x, g, inp = self.out[X], self.out[G], self.inp
        if not (np.isfinite(x).all() and np.isfinite(g).all()):
            return False
        viol = max(float(np.max(inp[LBX] - x, initial=0.0)),
                   float(np.max(x - inp[UBX], initial=0.0)),
                   float(np.max(inp[LBG] - g, initial=0.0)),
                   float(np.max(g - inp[UBG], initial=0.0)))
        return viol <= tol

    def _status(self) -> tuple[str, int]:
        try:
            stats = self.buffered.stats()
        except RuntimeError:
            return "unknown (no stats)", -1
        return str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))
