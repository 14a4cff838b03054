"""Screening: the problem without the plant's constraints, solved first from the full problem's
warm start; its plan, where it keeps every constraint, is the full problem's solution
(:class:`nmpcbench.controllers.nmpc.ocp.Screen`;
:class:`nmpcbench.controllers.nmpc.chain.SolverChain`'s module docstring, step 2).
"""

from __future__ import annotations

import math

import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.controllers.nmpc.bound import (
    LAM_G,
    LAM_G0,
    LAM_X,
    LAM_X0,
    LBG,
    LBX,
    UBG,
    UBX,
    X0,
    Bound,
    P,
    X,
)
from nmpcbench.controllers.nmpc.ocp import Ocp, Screen
from nmpcbench.controllers.nmpc.solvers import NlpSolver
from nmpcbench.core.buffers import BufferedFunction


class Screening:
    """The reduced problem's solver, its buffers and the lifted plan (module docstring)."""

    def __init__(self, ocp: Ocp, screen: Screen,
                 solver: NlpSolver | tuple[NlpSolver, NlpSolver], tol: float) -> None:
        self.sc, self.tol = screen, tol
        self.bound = Bound(solver)
        self.violation = Buffered(screen.violation)
        self._v_in = self.violation.inputs[0].reshape(-1)
        self._v_out = self.violation.outputs[0].reshape(-1)
        self.x = np.zeros(ocp.n_var)
        self.lam_x = np.zeros(ocp.n_var)
        self.lam_x[screen.slack_idx] = screen.slack_lam  # never overwritten: set once
        self.lam_g = np.zeros(ocp.lbg.size)
        self.iters, self.next = -1, True
        # views of z_0's bounds in the reduced problem's inputs (run writes them every step)
        self._nz = nz = screen.ocp.nz
        self._z0_lb, self._z0_ub = self.bound.inp[LBX][:nz], self.bound.inp[UBX][:nz]

    def reset(self) -> None:
        red, inp = self.sc.ocp, self.bound.inp
        self.bound.reset()
        inp[LBX][:] = red.lbx
        inp[UBX][:] = red.ubx
        inp[LBG][:] = red.lbg
        inp[UBG][:] = red.ubg
        self.next = True

    def run(self, full: list[np.ndarray]) -> str:
        """Solve the reduced problem from the full problem's prepared inputs ``full``; on
        ``"kept"`` the lifted plan and multipliers are in ``x``, ``lam_x``, ``lam_g``."""
        self.gather(full)
        ok, _, self.iters = self.bound.run()
        if not ok:
            return "failed"
        if self.violates():
            return "violates"
        self.lift()
        return "kept"

    def violates(self) -> bool:
        """Does the reduced solution violate a constraint of the full problem?"""
        self._v_in[:] = self.bound.out[X]
        self.violation()
        return bool(self._v_out[0] > 0.0)

    def lift(self) -> None:
        """The reduced solution in the full layout: ``x``, ``lam_x``, ``lam_g``."""
        sc, out = self.sc, self.bound.out
        self.x[sc.var_idx] = out[X]  # the slacks stay 0
        self.lam_x[sc.var_idx] = out[LAM_X]  # the slacks' multipliers: -rho (set once)
        self.lam_g[sc.g_idx] = out[LAM_G]  # the rows' multipliers stay 0

    def gather(self, full: list[np.ndarray]) -> None:
        """The reduced problem's warm start, parameters and z_0 bounds from the full
        problem's prepared inputs ``full``."""
        sc, inp, nz = self.sc, self.bound.inp, self._nz
        full[X0].take(sc.var_idx, out=inp[X0])
        full[LAM_X0].take(sc.var_idx, out=inp[LAM_X0])
        full[LAM_G0].take(sc.g_idx, out=inp[LAM_G0])
        inp[P][:] = full[P]
        self._z0_lb[:] = full[LBX][:nz]
        self._z0_ub[:] = full[UBX][:nz]

    def run_fused(self, commit: BufferedFunction, violation: np.ndarray,
                  finite: np.ndarray) -> str:
        """:meth:`run` on inputs that :class:`.bookkeeping.Prepare` wrote: ``commit`` (a bound
        :class:`.bookkeeping.Commit`) writes the violation into ``violation``, ``x . 0`` into
        ``finite`` (NaN where ``x`` is not finite: the check of ``Bound`` in the same
        dispatch), the lifted plan and the next warm start."""
        ok, _, self.iters = self.bound.run()  # (the bound does not check finiteness)
        if not ok:
            return "failed"
        commit()
        if math.isnan(finite[0]):  # as Bound's check: a non-finite solution failed
            return "failed"
        return "violates" if violation[0] > 0.0 else "kept"

    def inactive(self, x: np.ndarray) -> bool:
        """Does the full plan ``x``, slacks zeroed, keep every constraint by more than tol?"""
        x.take(self.sc.var_idx, out=self._v_in)
        self.violation()
        return bool(self._v_out[0] < -self.tol)
