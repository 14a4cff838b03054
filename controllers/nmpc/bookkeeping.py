"""The solver chain's per-step bookkeeping as two buffered CasADi Functions (``fused``).

On the small cases a screening solve takes 30-50 us and the numpy bookkeeping around it
(initial stage, rates, the screening's gathers, the violation, the lifted plan and the
shifted warm start) about 20 numpy calls of ~1 us each. Here that work is two dispatches of
MX Functions built once with the chain and bound to its buffers
(:class:`~nmpcbench.core.buffers.BufferedFunction`):

- :class:`Prepare` (step 1 of :mod:`.chain`): from the next warm start (``warm``: the last
  accepted solution shifted by one stage, or the cold guess), ``x_hat``, ``u(k-1)`` and the
  reference window, writes the primary solver's ``x0, p, lbx, ubx, lam_x0, lam_g0`` (z_0
  scaled into the bounds and the warm start, the rates consistent with the inputs) and, with
  screening, the screening solver's (the gathers of the reduced problem's variables and rows);
- :class:`Commit` (step 4 after screening): from the screening solver's solution, writes the
  largest violation of the full problem's constraints, the lifted plan and the next warm start
  (that plan and its multipliers shifted). The lifted plan is double-buffered: it is written
  into the array that is not the current plan, so a rejected screening plan leaves the last
  accepted one for the fallback; the chain flips to it where it keeps the plan. The warm start
  it writes may be overwritten: every step that does not keep the screening plan writes the
  next warm start again (a full solution's or the fallback's shift).

Exactness: the Functions do the numpy path's IEEE operations in its order (``(x - offset) /
scale``, ``0.5 * (u_to - u_from)``, gathers and scatters as copies), so the closed loops are
bit-identical (``tests/test_nmpc_bookkeeping.py``, ``benchmarks/compare_nmpc_loops.py``). The
shift's keep factors are an input (``keep``), not a constant, so that ``x * 0`` stays a
multiplication (CasADi folds a product with a constant zero to ``+0``, numpy gives ``-0`` for a
negative ``x``).

The chain uses them where :func:`worth_fusing` says they cost less than the numpy path: an MX
Function's virtual machine copies whole vectors between its nodes, so its cost grows with the
decision vector, the numpy path's hardly (``benchmarks/bench_nmpc_step.py``,
``nmpc_notes.md``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from nmpcbench.controllers.nmpc.bound import LAM_G, LAM_G0, LAM_X, LAM_X0, LBX, UBX, X0, P, X
from nmpcbench.controllers.nmpc.ocp import Ocp, Screen
from nmpcbench.core.buffers import BufferedFunction

#: the solver inputs :class:`Prepare` writes, in its output order (per solver)
PREPARED = (X0, P, LBX, UBX, LAM_X0, LAM_G0)

#: the largest decision vector (entries) for which :func:`worth_fusing` fuses. Measured
#: (``nmpc_notes.md``, "The step's bookkeeping"; ``benchmarks/bench_nmpc_bookkeeping.py``):
#: the two Functions cost 0.3-0.7 of the numpy path's time from 23 to 1286 variables (every
#: shipped case), 0.91 at 3206 (the non-minimum-phase tank with horizon 200), 1.09 at 4806
#: (horizon 300) and 1.18 at 6406 (horizon 400), in a tight loop. The rule weighs prepare and
#: commit together; a step without a screening solve pays prepare alone, which crosses numpy's
#: cost near 2700 variables (0.99 at 2726): there, up to 4000, such a step pays ~1 us more on a
#: solve of several ms. No shipped case is in that range.
MAX_FUSED_VARS = 4000


def worth_fusing(n_var: int) -> bool:
    """Do the fused Functions cost less than the numpy path for ``n_var`` variables?"""
    return n_var <= MAX_FUSED_VARS


def _idx(a: np.ndarray) -> list[int]:
    return [int(i) for i in np.asarray(a).ravel()]


def prepare_function(ocp: Ocp, screen: Screen | None = None) -> ca.Function:
    """``(warm_x, warm_lam_x, warm_lam_g, x_hat, u_prev, ref) -> (x0, p, lbx, ubx, lam_x0,
    lam_g0)`` of the primary solver, and the same six of the screening solver where ``screen``
    is given (module docstring)."""
    n_var, n_g = ocp.n_var, ocp.lbg.size
    nz, s = ocp.nz, ocp.u_idx.shape[1]
    n = nz - s
    wx, wlx, wlg = (ca.MX.sym(name, size) for name, size in
                    (("warm_x", n_var), ("warm_lam_x", n_var), ("warm_lam_g", n_g)))
    x_hat, u_prev = ca.MX.sym("x_hat", n), ca.MX.sym("u_prev", s)
    ref = ca.MX.sym("ref", ocp.nlp["p"].numel())
    off, scale = ocp.z_offset, ocp.z_scale
    z0 = ca.vertcat(x_hat - ca.DM(off[:n]), u_prev - ca.DM(off[n:])) / ca.DM(scale)
    x0 = ca.vertcat(z0, wx[nz:])
    w, to, frm = ocp.rate_indices()
    x0[_idx(w)] = 0.5 * (x0[_idx(to)] - x0[_idx(frm)])
    outs = [x0, ref, _with_z0(z0, ocp.lbx), _with_z0(z0, ocp.ubx), wlx, wlg]
    names = ["x0", "p", "lbx", "ubx", "lam_x0", "lam_g0"]
    if screen is not None:
        red = screen.ocp
        if red.nz != nz:
            raise ValueError(f"screening problem's z_0 has {red.nz} entries, the full {nz}")
        var, rows = _idx(screen.var_idx), _idx(screen.g_idx)
        outs += [x0[var], ref, _with_z0(z0, red.lbx), _with_z0(z0, red.ubx), wlx[var],
                 wlg[rows]]
        names += [f"screen_{name}" for name in names]
    return ca.Function("nmpc_prepare", [wx, wlx, wlg, x_hat, u_prev, ref], outs,
                       ["warm_x", "warm_lam_x", "warm_lam_g", "x_hat", "u_prev", "ref"], names)


def _with_z0(z0: ca.MX, bounds: np.ndarray) -> ca.MX:
    """``bounds`` (constant) with its first entries, z_0's, replaced by ``z0``."""
    return ca.vertcat(z0, ca.DM(bounds[z0.numel():]))


def commit_function(ocp: Ocp, screen: Screen,
                    violation: ca.Function | None = None) -> ca.Function:
    """``(x, lam_x, lam_g, keep, u_offset, u_scale, zeros) -> (violation, plan, warm_x,
    warm_lam_x, warm_lam_g, u, finite)`` (module docstring):

    - ``plan``: the screening solution ``x`` lifted into the full problem's layout (slacks
      zero); ``violation``: its largest violation of the full problem's constraints;
    - ``warm_*``: the next warm start, the lifted plan and multipliers (the slacks'
      ``screen.slack_lam``, the other rows' zero) shifted by one stage (``keep``:
      ``ocp.shift_keep``);
    - ``u``: the plan's first input in input units, ``u_offset + u_scale * plan[u_idx[0]]``;
    - ``finite``: ``x . zeros``, NaN exactly where ``x`` has an inf or a NaN (as
      :func:`.bound.finite`).

    ``keep``, ``u_offset``, ``u_scale`` and ``zeros`` are inputs, not constants, so that no
    product with a constant zero or one, or sum with a constant zero, is folded. ``violation``:
    the Function that evaluates ``screen.violation`` (the chain's compiled one: interpreted, it
    is most of the commit's time on the longer horizons), None for ``screen.violation``."""
    n_var, n_g = ocp.n_var, ocp.lbg.size
    red = screen.ocp
    xr, lxr = ca.MX.sym("x", red.n_var), ca.MX.sym("lam_x", red.n_var)
    lgr, keep = ca.MX.sym("lam_g", red.lbg.size), ca.MX.sym("keep", n_var)
    s = ocp.u_idx.shape[1]
    u_off, u_scale = ca.MX.sym("u_offset", s), ca.MX.sym("u_scale", s)
    zeros = ca.MX.sym("zeros", red.n_var)
    var, rows = _idx(screen.var_idx), _idx(screen.g_idx)
    plan = ca.MX(ca.DM.zeros(n_var))
    plan[var] = xr
    base = np.zeros(n_var)
    base[screen.slack_idx] = screen.slack_lam
    lam_x = ca.MX(ca.DM(base))
    lam_x[var] = lxr
    lam_g = ca.MX(ca.DM.zeros(n_g))
    lam_g[rows] = lgr
    shift, shift_g = _idx(ocp.shift_idx), _idx(ocp.shift_g_idx)
    viol = (screen.violation if violation is None else violation)(xr)
    outs = [viol, plan, plan[shift] * keep, lam_x[shift] * keep, lam_g[shift_g],
            u_off + u_scale * plan[_idx(ocp.u_idx[0])], ca.dot(xr, zeros)]
    return ca.Function("nmpc_commit", [xr, lxr, lgr, keep, u_off, u_scale, zeros], outs,
                       ["x", "lam_x", "lam_g", "keep", "u_offset", "u_scale", "zeros"],
                       ["violation", "plan", "warm_x", "warm_lam_x", "warm_lam_g", "u",
                        "finite"])


class Prepare:
    """:func:`prepare_function` bound to the chain's buffers: ``warm`` (the three arrays of
    the next warm start) in, the solvers' inputs out; ``x_hat``, ``u_prev``, ``ref`` are its own
    input arrays (flat), to be written before each call.

    Args:
        ocp, screen: as :func:`prepare_function`.
        warm: the next warm start's ``(x, lam_x, lam_g)``, flat float64 arrays.
        primary, screening: the solvers' input buffers (``Buffered.inputs``, 2-d), or None
            for no screening.
    """

    def __init__(self, ocp: Ocp, screen: Screen | None, warm: tuple[np.ndarray, ...],
                 primary: list[np.ndarray], screening: list[np.ndarray] | None) -> None:
        fn = prepare_function(ocp, screen if screening is not None else None)
        outs = [primary[i] for i in PREPARED]
        if screening is not None:
            outs += [screening[i] for i in PREPARED]
        ins: list[np.ndarray | None] = [a.reshape(1, -1) for a in warm]
        self._b = BufferedFunction(fn, [*ins, None, None, None], outs)
        self.x_hat, self.u_prev, self.ref = (a.reshape(-1) for a in self._b.inputs[3:])

    def __call__(self) -> None:
        self._b()


class Commit:
    """:func:`commit_function` bound twice (module docstring): ``self[side]`` reads the
    screening solver's outputs and writes ``plans[side]``, the next warm start ``warm``,
    ``violation`` and ``finite`` (flat 1-arrays) and ``u`` (the plan's first input, input
    units).

    Args:
        ocp, screen, violation: as :func:`commit_function`.
        solution: the screening solver's output buffers (``Buffered.outputs``, 2-d).
        plans: the two arrays the chain's plan alternates between (flat, ``ocp.n_var``).
        warm: the next warm start's ``(x, lam_x, lam_g)``, flat.
    """

    def __init__(self, ocp: Ocp, screen: Screen, violation: ca.Function | None,
                 solution: list[np.ndarray],
                 plans: tuple[np.ndarray, np.ndarray], warm: tuple[np.ndarray, ...]) -> None:
        fn = commit_function(ocp, screen, violation)
        first = BufferedFunction(
            fn, [solution[X], solution[LAM_X], solution[LAM_G], None, None, None, None],
            [None, plans[0].reshape(1, -1), *(a.reshape(1, -1) for a in warm), None, None])
        for arr, value in zip(first.inputs[3:6], (ocp.shift_keep, ocp.u_offset, ocp.u_scale),
                              strict=True):
            arr[...] = value
        outs = list(first.outputs)
        outs[1] = plans[1].reshape(1, -1)
        self._sides = (first, first.bound_to(first.inputs, outs))
        self.violation, self.u, self.finite = (first.outputs[i].reshape(-1) for i in (0, 5, 6))

    def __getitem__(self, side: int) -> BufferedFunction:
        return self._sides[side]
