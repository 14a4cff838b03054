"""One NMPC solve per control step: warm start, the primary solver, IPOPT as fallback, the plan.

Per call of :meth:`SolverChain.solve` (steps 2-4 of the controller's step):

1. write the initial stage ``z_0 = (x_hat(k), u(k-1))`` (scaled) into the bounds and the
   warm start, the reference window into the parameters, and make the warm start's input
   rates consistent with its inputs (:meth:`Ocp.make_consistent`);
2. screening (where a :class:`~nmpcbench.controllers.nmpc.ocp.Screen` is given): solve the
   problem without the plant's constraints from the same warm start, with the primary solver;
   if it succeeds and its plan satisfies every constraint, that plan is the full problem's
   solution too (see ``Screen``): lift it into the full layout (slacks zero) and accept it.
   Otherwise go on with the full problem. After a full solve whose plan has a constraint
   active (within ``tol``), the next step skips screening (the constraint is likely still
   active), until a full plan has every constraint inactive again. ``info["screen"]`` says
   what happened: ``"kept"`` (the reduced plan was accepted), ``"violates"``, ``"failed"``
   (the reduced solve failed: then the retry solver, where there is one, gets the full
   problem at once; the primary solver on the full problem, with the same dynamics and cost,
   failed in every such step measured, 55 of 55 on quadrotor case 2 with the particle
   filter; the primary's ``status`` is then ``"screen_failed"``), ``"skipped"``;
   then run the primary solver from the warm start (the previous solution and multipliers
   shifted by one stage, or the cold guess with ``warm_start = "none"``). The screening and
   the primary solver may each be a pair (:class:`~.bound.Bound`): the Gauss-Newton SQP, and the
   exact-Hessian SQP that continues from its iterate and multipliers where it stops
   unconverged (``continuation = "exact"``: Gauss-Newton converges linearly where the
   residuals are large, Newton quadratically once close; the pair's iterations add up);
3. if it fails (its own status, an exception, or a non-finite result) and retry solvers are
   given (IPOPT by default; ``retry = "exact-ipopt"``: the SQP with the exact Hessian, then
   IPOPT), run them in turn from the *same* warm start until one succeeds;
4. an accepted solution becomes the plan and, shifted by one stage, the next warm start (a
   full problem's with the multipliers of the bounds and rows it keeps strictly set to zero,
   ``complementary``: :meth:`SolverChain._complementary`); otherwise apply the next input of
   the last accepted plan (``fallback = "plan"``) or hold u(k-1) (``"hold"``, also once the
   plan is used up), and shift the old warm start.

``info`` of every step: ``status``, ``iter``, ``success`` of the primary solver, ``fallback``
(the primary failed), ``source``: which produced the applied input, one of
:data:`SOURCES` (``"primary"``, ``"exact_fallback"``, ``"ipopt_fallback"``,
``"plan_fallback"``, ``"hold"``), and ``retry_status`` where a retry ran (the last one's
status). Study tables count these values per run.

Speed: every array the solvers read is a preallocated buffer (``Function.buffer``), written in
place; shifting is a gather (``ndarray.take``) into those buffers. Nothing is allocated per
step but the info dict, the applied input and what numpy's small operations allocate. On the
small cases (a solve of ~30-50 us) each numpy call of the bookkeeping costs about 1-3 % of the
step (more right after the solver, whose run evicts numpy's code and data from the caches), so
step 1 and, after a screening solve, step 4 are two dispatches of buffered CasADi Functions
(:mod:`.bookkeeping`, ``fused``: the next warm start is then an array of its own, which step 1
reads and a kept screening plan, a full solution's shift or the fallback's writes); above
:data:`.bookkeeping.MAX_FUSED_VARS` variables, where numpy costs less, the numpy path (the
array methods and ufuncs directly rather than the ``np.take`` / ``np.clip`` / ``.all()``
wrappers, and 1-d gathers rather than strided 2-d views; ``benchmarks/bench_nmpc_step.py``,
``nmpc_notes.md``). Both paths give the same bits.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from nmpcbench.controllers.nmpc.bookkeeping import Commit, Prepare, worth_fusing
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
    G,
    P,
    X,
)
from nmpcbench.controllers.nmpc.ocp import Ocp, Screen
from nmpcbench.controllers.nmpc.screening import Screening
from nmpcbench.controllers.nmpc.solvers import NlpSolver

SOURCES = ("primary", "exact_fallback", "ipopt_fallback", "plan_fallback", "hold")
#: ``source`` of a step whose input a retry solver made, by the solver's name
_RETRY_SOURCE = {"sqp": "exact_fallback", "ipopt": "ipopt_fallback"}

class _Z0Views:
    """Views of z_0 in the primary solver's bounds and warm start, of the parameters, and
    z's offsets and scale: what :meth:`SolverChain._prepare` writes every step."""

    def __init__(self, ocp: Ocp, inp: list[np.ndarray]) -> None:
        nz, n = ocp.nz, ocp.nz - ocp.u_idx.shape[1]
        self.lb, self.ub, self.x0, self.p = inp[LBX][:nz], inp[UBX][:nz], inp[X0][:nz], inp[P]
        self.lb_x, self.lb_u = self.lb[:n], self.lb[n:]
        self.x_off, self.u_off, self.scale = ocp.z_offset[:n], ocp.z_offset[n:], ocp.z_scale


class SolverChain:
    """The primary solver, an optional retry solver and the plan fallback (module docstring).

    Args:
        ocp: the built problem.
        primary: the solver tried first; retry: tried from the same warm start when the
            primary fails, a solver or several in turn (None or empty: no retry; an SQP
            retry is the exact-Hessian one, an ``"exact_fallback"``).
        fallback: ``"plan"`` or ``"hold"`` when every solver failed.
        warm: shift the last solution into the next warm start (False: the cold guess
            every step, multipliers zero).
        cold_guess: the scaled decision vector to start from (and always, if not ``warm``).
        screen: the reduced problem and its solver (the primary solver's kind, built on
            ``screen.ocp``), or None: no screening (module docstring).
        tol: the solvers' tolerance: a row within it of its bound counts as active.
        complementary: zero an accepted full solution's multipliers of the bounds and rows
            it keeps by more than ``tol`` before the warm start (:meth:`_complementary`);
            False: the multipliers as the solver returned them.
        fused: do steps 1 and 4 after a screening solve in the two buffered Functions of
            :mod:`.bookkeeping` (the same numbers, fewer dispatches); None: where
            :func:`.bookkeeping.worth_fusing` says so for the problem's size; False: numpy.
    """

    def __init__(self, ocp: Ocp, primary: NlpSolver | tuple[NlpSolver, NlpSolver],
                 retry: NlpSolver | Sequence[NlpSolver] | None, fallback: str,
                 warm: bool, cold_guess: np.ndarray,
                 screen: tuple[Screen, NlpSolver | tuple[NlpSolver, NlpSolver]] | None = None,
                 tol: float = 1e-6, complementary: bool = True,
                 fused: bool | None = None) -> None:
        self.ocp, self.fallback, self.warm = ocp, fallback, warm
        self.complementary = complementary
        self.primary = Bound(primary)
        solvers = () if retry is None else (retry,) if isinstance(retry, NlpSolver) else retry
        self.retries = tuple(Bound(r) for r in solvers)
        #: the last resort (IPOPT by default), or None
        self.retry = self.retries[-1] if self.retries else None
        self.screen: Screening | None = (
            Screening(ocp, screen[0], screen[1], tol) if screen is not None else None)
        self.tol = tol
        self._cold = cold_guess.copy()
        n_var, s = ocp.n_var, ocp.u_idx.shape[1]
        self._n = ocp.nz - s  # states in z
        self._tmp_x = np.empty(n_var)
        self._tmp_g = np.empty(ocp.shift_g_idx.size)
        self._tmp_lx = np.empty(n_var)
        # the last accepted solution (scaled) is _plans[_side]: the fused commit writes a
        # screening plan into the other one (bookkeeping's module docstring)
        self._plans = (np.empty(n_var), np.empty(n_var))
        self._side = 0
        self._plan_w = self._plans[0]
        # gathers on the rates' flat indices cost less than ufuncs on strided 2-d views
        self._rates_idx = ocp.rate_indices()
        self._z0_views = _Z0Views(ocp, self.primary.inp)
        self.fused = worth_fusing(n_var) if fused is None else fused
        inp = self.primary.inp
        self._prep: Prepare | None = None
        self._commit: Commit | None = None
        if self.fused:  # the next warm start apart from the solver's inputs, which _prep writes
            self._next = (np.zeros(n_var), np.zeros(n_var), np.zeros(ocp.lbg.size))
            sc_bound = None if screen is None else self.screen.bound.buffered
            self._prep = Prepare(ocp, None if screen is None else screen[0], self._next,
                                 self.primary.buffered.inputs,
                                 None if sc_bound is None else sc_bound.inputs)
            if sc_bound is not None:
                self.screen.bound.check_finite = False  # the commit checks (run_fused)
                self._commit = Commit(ocp, screen[0], self.screen.violation.fn,
                                      sc_bound.outputs, self._plans, self._next)
        else:  # the shift writes the next warm start into the solver's inputs, _prepare edits it
            self._next = (inp[X0], inp[LAM_X0], inp[LAM_G0])
        self.reset()

    def reset(self) -> None:
        """A new episode: the cold guess, zero multipliers, no accepted plan yet."""
        ocp = self.ocp
        for b in (self.primary, *self.retries):
            b.reset()
            b.inp[LBX][:] = ocp.lbx
            b.inp[UBX][:] = ocp.ubx
            b.inp[LBG][:] = ocp.lbg
            b.inp[UBG][:] = ocp.ubg
        if self.screen is not None:
            self.screen.reset()
        self._start_cold()
        self._side = 0
        self._plan_w = self._plans[0]
        self._plan_w[:] = self._cold
        self._plan_pos = ocp.N  # no accepted plan: the fallback holds the input
        self.n_fallbacks = 0

    @property
    def plan(self) -> np.ndarray:
        """The last accepted plan (before the first: the cold guess's inputs), input units,
        shape (N, s); its row ``plan_pos`` is the input for the current step."""
        return self.ocp.u_offset + self.ocp.u_scale * self._plan_w[self.ocp.u_idx]

    @property
    def plan_states(self) -> np.ndarray:
        """The predicted states x(k), ..., x(k+N) of the last accepted plan, state units,
        shape (N + 1, n) (before the first: the cold guess's); on a scenario tree
        (``ocp.z_nodes``) the nominal scenario's path."""
        ocp, n = self.ocp, self._n
        if ocp.z_nodes is not None:  # the tree's node blocks: node (k, 0) of every stage
            starts = [int(nodes[0]) for nodes in ocp.z_nodes]
        else:
            starts = [i * (ocp.nz + ocp.n_stage) for i in range(ocp.N + 1)]
        z = np.array([self._plan_w[i: i + n] for i in starts])
        return ocp.z_offset[:n] + ocp.z_scale[:n] * z

    @property
    def solution(self) -> np.ndarray:
        """The last accepted solution, the scaled decision vector of ``ocp`` (a copy)."""
        return self._plan_w.copy()

    @property
    def plan_pos(self) -> int:
        """Steps since the last accepted solve (N or more: no plan left)."""
        return self._plan_pos

    def _start_cold(self) -> None:
        x, lam_x, lam_g = self._next
        x[:] = self._cold
        lam_x[:] = 0.0
        lam_g[:] = 0.0

    def _make_consistent(self) -> None:
        """Rates of the warm start = differences of its inputs (as Ocp.make_consistent: the
        rate is scaled by twice the input scale; a scenario tree's by its index arrays)."""
        w, to, frm = self._rates_idx
        x0 = self.primary.inp[X0]
        x0[w] = 0.5 * (x0[to] - x0[frm])

    def solve(self, x_hat: np.ndarray, u_prev: np.ndarray,
              ref: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The input to apply now (physical units, before clipping) and the step's info.

        The module docstring's steps: :meth:`_prepare` (1), :meth:`_screen` (2), the full
        problem's :meth:`_solve_full` (2-3: the primary solver, then the retry), and
        :meth:`_accept_full` or :meth:`_fall_back` (4)."""
        self._prepare(x_hat, u_prev, ref)
        info: dict[str, Any] = {}
        if self._screen(info):
            if self._commit is not None:  # the commit wrote the plan's first input
                return self._commit.u.copy(), info
            return self._apply(True, info, u_prev)
        used = self._solve_full(info)
        if used is not None:
            self._accept_full(used, info)
        else:
            self._fall_back()
        return self._apply(used is not None, info, u_prev)

    def _prepare(self, x_hat: np.ndarray, u_prev: np.ndarray, ref: np.ndarray) -> None:
        """Step 1: the initial stage (scaled) into the bounds and the warm start, the
        reference into the parameters, the warm start's rates consistent with its inputs."""
        if not self.warm:
            self._start_cold()
        prep = self._prep
        if prep is not None:  # the same operations in one dispatch (bookkeeping.Prepare)
            prep.x_hat[:] = x_hat
            prep.u_prev[:] = u_prev
            prep.ref[:] = ref
            prep()
            return
        v = self._z0_views
        z0 = v.lb
        np.subtract(x_hat, v.x_off, out=v.lb_x)
        np.subtract(u_prev, v.u_off, out=v.lb_u)
        z0 /= v.scale
        v.ub[:] = z0
        v.x0[:] = z0
        v.p[:] = ref
        self._make_consistent()

    def _screen(self, info: dict[str, Any]) -> bool:
        """Step 2, screening: True where the reduced problem's plan was accepted (it is then
        the plan and the next warm start, and ``info`` is complete but for ``source``)."""
        sc = self.screen
        if sc is None:
            return False
        if not sc.next:
            info["screen"] = "skipped"
            return False
        commit = self._commit
        if commit is None:
            info["screen"] = sc.run(self.primary.inp)
        else:  # the inputs are prepared; the commit writes the plan into the unused side
            info["screen"] = sc.run_fused(commit[1 - self._side], commit.violation,
                                           commit.finite)
        if info["screen"] != "kept":
            return False
        info.update(status="Solve_Succeeded", success=True, iter=sc.iters, fallback=False,
                    source="primary")
        if commit is None:
            self._accept(sc.x, sc.lam_x, sc.lam_g)
        else:  # the commit wrote the plan and the next warm start
            self._side = 1 - self._side
            self._plan_w = self._plans[self._side]
            self._plan_pos = 0
        return True

    def _solve_full(self, info: dict[str, Any]) -> Bound | None:
        """Steps 2-3 on the full problem: the primary solver, and where it fails the retry
        from the same warm start; the solver whose solution is accepted, or None."""
        sc = self.screen
        if sc is not None and info["screen"] == "failed" and self.retries:
            # the primary solver did not converge without the constraints: straight to the
            # retry (module docstring)
            ok, status, iters = False, "screen_failed", sc.iters
        else:
            ok, status, iters = self.primary.run()
        info.update(status=status, success=ok, iter=iters, fallback=not ok)
        if ok:
            return self.primary
        return self._retry(info)

    def _retry(self, info: dict[str, Any]) -> Bound | None:
        """Step 3: the retry solvers in turn from the primary's inputs; the first that
        succeeds, or None."""
        inp = self.primary.inp
        for retry in self.retries:
            rin = retry.inp
            for i in (X0, P, LBX, UBX, LAM_X0, LAM_G0):
                rin[i][:] = inp[i]
            ok, info["retry_status"], _ = retry.run()
            if ok:
                return retry
        return None

    def _accept_full(self, used: Bound, info: dict[str, Any]) -> None:
        """Step 4, accepted: ``used``'s solution is the plan and, shifted, the next warm
        start; screening runs next step where no constraint of the plan is active."""
        out = used.out
        if self.screen is not None:
            self.screen.next = self.screen.inactive(out[X])
        if self.complementary:
            self._complementary(used)
        self._accept(out[X], out[LAM_X], out[LAM_G])
        info["source"] = ("primary" if used is self.primary
                          else _RETRY_SOURCE[used.solver.name])

    def _complementary(self, used: Bound) -> None:
        """Zero ``used``'s multipliers of the bounds and inequality rows that its solution
        keeps by more than ``tol``, in place, before they become the next warm start.

        At a KKT point those multipliers are zero (complementarity); an interior-point solver
        (IPOPT, and the SQP's HPIPM QPs) returns them small but nonzero (1e-11..1e-7 on the
        quadruple tank's horizon 80), and an active-set QP solver (qrqp, the screening solve's
        default) reads a nonzero multiplier as an active bound, starts from ~160 wrongly
        active bounds and drops them one per iteration: 400 ms per QP against ~1 ms
        (``nmpc_notes.md``). Equality rows and fixed variables keep theirs."""
        out, inp, tol = used.out, used.inp, self.tol
        x, g = out[X], out[G]
        free_x = (x - inp[LBX] > tol) & (inp[UBX] - x > tol)
        out[LAM_X][free_x] = 0.0
        free_g = (g - inp[LBG] > tol) & (inp[UBG] - g > tol)
        out[LAM_G][free_g] = 0.0

    def _fall_back(self) -> None:
        """Step 4, every solver failed: the old warm start shifted by one stage, the plan one
        step older (:meth:`_apply` takes its next input or holds)."""
        inp = self.primary.inp
        if self.screen is not None:
            self.screen.next = True
        self.n_fallbacks += 1
        self._plan_pos += 1
        if self.fused:  # the next warm start is not the solver's input
            self._shift(inp[X0], inp[LAM_X0], inp[LAM_G0])
            return
        np.copyto(self._tmp_x, inp[X0])
        np.copyto(self._tmp_lx, inp[LAM_X0])
        np.copyto(self._tmp_g, inp[LAM_G0])
        self._shift(self._tmp_x, self._tmp_lx, self._tmp_g)

    def _accept(self, x: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray) -> None:
        """``x`` becomes the plan, and shifted by one stage, the next warm start."""
        self._plan_w[:] = x
        self._plan_pos = 0
        self._shift(x, lam_x, lam_g)

    def _apply(self, ok: bool, info: dict[str, Any],
               u_prev: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The input of the plan (or the held one) and the finished info."""
        ocp = self.ocp
        if self._plan_pos < ocp.N and (ok or self.fallback == "plan"):
            if not ok:
                info["source"] = "plan_fallback"
            w = self._plan_w[ocp.u_idx[self._plan_pos]]
            return ocp.u_offset + ocp.u_scale * w, info
        info["source"] = "hold"
        return u_prev, info

    def _shift(self, x: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray) -> None:
        """Next warm start = ``x`` (and multipliers) shifted by one stage."""
        ocp = self.ocp
        nx, nlx, nlg = self._next
        # (the array methods: np.take's Python wrapper costs as much as the gather itself)
        x.take(ocp.shift_idx, out=nx)
        nx *= ocp.shift_keep
        lam_x.take(ocp.shift_idx, out=nlx)
        nlx *= ocp.shift_keep
        lam_g.take(ocp.shift_g_idx, out=nlg)
