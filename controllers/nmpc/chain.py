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
   the primary solver may each be a pair (:class:`_Bound`): the Gauss-Newton SQP, and the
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

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.controllers.nmpc.bookkeeping import Commit, Prepare, worth_fusing
from nmpcbench.controllers.nmpc.ocp import Ocp, Screen
from nmpcbench.controllers.nmpc.solvers import NlpSolver
from nmpcbench.core.buffers import BufferedFunction

SOURCES = ("primary", "exact_fallback", "ipopt_fallback", "plan_fallback", "hold")
#: ``source`` of a step whose input a retry solver made, by the solver's name
_RETRY_SOURCE = {"sqp": "exact_fallback", "ipopt": "ipopt_fallback"}

# nlpsol's input and output order
_X0, _P, _LBX, _UBX, _LBG, _UBG, _LAM_X0, _LAM_G0 = range(8)
_X, _F, _G, _LAM_X, _LAM_G = range(5)


def _flat(arrays: list[np.ndarray]) -> list[np.ndarray]:
    """Flat views of a Buffered's vector buffers (they are (1, n) arrays)."""
    return [a.reshape(-1) for a in arrays]


def _finite(x: np.ndarray, zeros: np.ndarray) -> bool:
    """Is every entry of ``x`` finite? ``x . zeros`` is NaN exactly where an entry is inf or
    NaN (and 0 otherwise: no overflow), one BLAS call where ``np.isfinite(x).all()`` costs a
    few numpy dispatches (7 % of the CSTR's step, measured). Only checked after a solver
    reported success; where ``x`` has an inf there (never seen), numpy warns of an invalid
    value in ``dot``."""
    return not math.isnan(x.dot(zeros))


class _Bound:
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
        self.inp = _flat(self.buffered.inputs)
        self.out = _flat(self.buffered.outputs)
        self._zeros = np.zeros(self.out[_X].size)  # for _finite
        #: check that an accepted solution is finite (False: the caller does, as the fused
        #: commit of a screening solve, bookkeeping.Commit's ``finite``)
        self.check_finite = True
        self.then = None if then is None else _Bound(then)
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
        if not (np.isfinite(out[_X]).all() and np.isfinite(out[_LAM_G]).all()):
            return ok, status, iters
        self.n_continued += 1
        for i in (_P, _LBX, _UBX, _LBG, _UBG):
            np.copyto(then.inp[i], self.inp[i])
        np.copyto(then.inp[_X0], out[_X])
        np.copyto(then.inp[_LAM_X0], out[_LAM_X])
        np.copyto(then.inp[_LAM_G0], out[_LAM_G])
        ok, status, more = then._evaluate()
        if ok:
            self.n_continued_ok += 1
            for i in (_X, _F, _G, _LAM_X, _LAM_G):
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
        return not self.check_finite or _finite(self.out[_X], self._zeros)

    def _stalled_ok(self, status: str) -> bool:
        """A stalled SQP at a primal-feasible, finite point (see ``NlpSolver.stall_tol``)."""
        tol = self.solver.stall_tol
        if tol is None or status != "Search_Direction_Becomes_Too_Small":
            return False
        x, g, inp = self.out[_X], self.out[_G], self.inp
        if not (np.isfinite(x).all() and np.isfinite(g).all()):
            return False
        viol = max(float(np.max(inp[_LBX] - x, initial=0.0)),
                   float(np.max(x - inp[_UBX], initial=0.0)),
                   float(np.max(inp[_LBG] - g, initial=0.0)),
                   float(np.max(g - inp[_UBG], initial=0.0)))
        return viol <= tol

    def _status(self) -> tuple[str, int]:
        try:
            stats = self.buffered.stats()
        except RuntimeError:
            return "unknown (no stats)", -1
        return str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))


class _Z0Views:
    """Views of z_0 in the primary solver's bounds and warm start, of the parameters, and
    z's offsets and scale: what :meth:`SolverChain._prepare` writes every step."""

    def __init__(self, ocp: Ocp, inp: list[np.ndarray]) -> None:
        nz, n = ocp.nz, ocp.nz - ocp.u_idx.shape[1]
        self.lb, self.ub, self.x0, self.p = inp[_LBX][:nz], inp[_UBX][:nz], inp[_X0][:nz], inp[_P]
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
        self.primary = _Bound(primary)
        solvers = () if retry is None else (retry,) if isinstance(retry, NlpSolver) else retry
        self.retries = tuple(_Bound(r) for r in solvers)
        #: the last resort (IPOPT by default), or None
        self.retry = self.retries[-1] if self.retries else None
        self.screen: _Screening | None = (
            _Screening(ocp, screen[0], screen[1], tol) if screen is not None else None)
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
        # the warm start's rates and the inputs they difference, flat index arrays (a scenario
        # tree's from ocp.rates); gathers on them cost less than ufuncs on strided 2-d views
        self._rates_idx = ocp.rates if ocp.rates is not None else (
            ocp.w_idx.ravel(), ocp.up_idx[1:].ravel(), ocp.up_idx[:-1].ravel())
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
            self._next = (inp[_X0], inp[_LAM_X0], inp[_LAM_G0])
        self.reset()

    def reset(self) -> None:
        """A new episode: the cold guess, zero multipliers, no accepted plan yet."""
        ocp = self.ocp
        for b in (self.primary, *self.retries):
            b.reset()
            b.inp[_LBX][:] = ocp.lbx
            b.inp[_UBX][:] = ocp.ubx
            b.inp[_LBG][:] = ocp.lbg
            b.inp[_UBG][:] = ocp.ubg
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
        x0 = self.primary.inp[_X0]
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

    def _solve_full(self, info: dict[str, Any]) -> _Bound | None:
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

    def _retry(self, info: dict[str, Any]) -> _Bound | None:
        """Step 3: the retry solvers in turn from the primary's inputs; the first that
        succeeds, or None."""
        inp = self.primary.inp
        for retry in self.retries:
            rin = retry.inp
            for i in (_X0, _P, _LBX, _UBX, _LAM_X0, _LAM_G0):
                rin[i][:] = inp[i]
            ok, info["retry_status"], _ = retry.run()
            if ok:
                return retry
        return None

    def _accept_full(self, used: _Bound, info: dict[str, Any]) -> None:
        """Step 4, accepted: ``used``'s solution is the plan and, shifted, the next warm
        start; screening runs next step where no constraint of the plan is active."""
        out = used.out
        if self.screen is not None:
            self.screen.next = self.screen.inactive(out[_X])
        if self.complementary:
            self._complementary(used)
        self._accept(out[_X], out[_LAM_X], out[_LAM_G])
        info["source"] = ("primary" if used is self.primary
                          else _RETRY_SOURCE[used.solver.name])

    def _complementary(self, used: _Bound) -> None:
        """Zero ``used``'s multipliers of the bounds and inequality rows that its solution
        keeps by more than ``tol``, in place, before they become the next warm start.

        At a KKT point those multipliers are zero (complementarity); an interior-point solver
        (IPOPT, and the SQP's HPIPM QPs) returns them small but nonzero (1e-11..1e-7 on the
        quadruple tank's horizon 80), and an active-set QP solver (qrqp, the screening solve's
        default) reads a nonzero multiplier as an active bound, starts from ~160 wrongly
        active bounds and drops them one per iteration: 400 ms per QP against ~1 ms
        (``nmpc_notes.md``). Equality rows and fixed variables keep theirs."""
        out, inp, tol = used.out, used.inp, self.tol
        x, g = out[_X], out[_G]
        free_x = (x - inp[_LBX] > tol) & (inp[_UBX] - x > tol)
        out[_LAM_X][free_x] = 0.0
        free_g = (g - inp[_LBG] > tol) & (inp[_UBG] - g > tol)
        out[_LAM_G][free_g] = 0.0

    def _fall_back(self) -> None:
        """Step 4, every solver failed: the old warm start shifted by one stage, the plan one
        step older (:meth:`_apply` takes its next input or holds)."""
        inp = self.primary.inp
        if self.screen is not None:
            self.screen.next = True
        self.n_fallbacks += 1
        self._plan_pos += 1
        if self.fused:  # the next warm start is not the solver's input
            self._shift(inp[_X0], inp[_LAM_X0], inp[_LAM_G0])
            return
        np.copyto(self._tmp_x, inp[_X0])
        np.copyto(self._tmp_lx, inp[_LAM_X0])
        np.copyto(self._tmp_g, inp[_LAM_G0])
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


class _Screening:
    """The reduced problem's solver, its buffers and the lifted plan (module docstring)."""

    def __init__(self, ocp: Ocp, screen: Screen,
                 solver: NlpSolver | tuple[NlpSolver, NlpSolver], tol: float) -> None:
        self.sc, self.tol = screen, tol
        self.bound = _Bound(solver)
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
        self._z0_lb, self._z0_ub = self.bound.inp[_LBX][:nz], self.bound.inp[_UBX][:nz]

    def reset(self) -> None:
        red, inp = self.sc.ocp, self.bound.inp
        self.bound.reset()
        inp[_LBX][:] = red.lbx
        inp[_UBX][:] = red.ubx
        inp[_LBG][:] = red.lbg
        inp[_UBG][:] = red.ubg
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
        self._v_in[:] = self.bound.out[_X]
        self.violation()
        return bool(self._v_out[0] > 0.0)

    def lift(self) -> None:
        """The reduced solution in the full layout: ``x``, ``lam_x``, ``lam_g``."""
        sc, out = self.sc, self.bound.out
        self.x[sc.var_idx] = out[_X]  # the slacks stay 0
        self.lam_x[sc.var_idx] = out[_LAM_X]  # the slacks' multipliers: -rho (set once)
        self.lam_g[sc.g_idx] = out[_LAM_G]  # the rows' multipliers stay 0

    def gather(self, full: list[np.ndarray]) -> None:
        """The reduced problem's warm start, parameters and z_0 bounds from the full
        problem's prepared inputs ``full``."""
        sc, inp, nz = self.sc, self.bound.inp, self._nz
        full[_X0].take(sc.var_idx, out=inp[_X0])
        full[_LAM_X0].take(sc.var_idx, out=inp[_LAM_X0])
        full[_LAM_G0].take(sc.g_idx, out=inp[_LAM_G0])
        inp[_P][:] = full[_P]
        self._z0_lb[:] = full[_LBX][:nz]
        self._z0_ub[:] = full[_UBX][:nz]

    def run_fused(self, commit: BufferedFunction, violation: np.ndarray,
                  finite: np.ndarray) -> str:
        """:meth:`run` on inputs that :class:`.bookkeeping.Prepare` wrote: ``commit`` (a bound
        :class:`.bookkeeping.Commit`) writes the violation into ``violation``, ``x . 0`` into
        ``finite`` (NaN where ``x`` is not finite: the check of ``_Bound`` in the same
        dispatch), the lifted plan and the next warm start."""
        ok, _, self.iters = self.bound.run()  # (the bound does not check finiteness)
        if not ok:
            return "failed"
        commit()
        if math.isnan(finite[0]):  # as _Bound's check: a non-finite solution failed
            return "failed"
        return "violates" if violation[0] > 0.0 else "kept"

    def inactive(self, x: np.ndarray) -> bool:
        """Does the full plan ``x``, slacks zeroed, keep every constraint by more than tol?"""
        x.take(self.sc.var_idx, out=self._v_in)
        self.violation()
        return bool(self._v_out[0] < -self.tol)
