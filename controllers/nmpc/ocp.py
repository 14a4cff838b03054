"""Construction of the NMPC optimal-control problem (multiple shooting), built by ``NMPC.build``.

Cost (paper eq. 5, plus an optional effort term and the soft state box):

    J = sum_{i=1..N} sum_c q_c ((r_c(k+i) - x_c(k+i)) / e_c)^2        tracking, eq. 5 first sum
      + sum_{i=0..N-1} sum_j r_j ((u_j(k+i) - u_j(k+i-1)) / du_j)^2    input rate, eq. 5 second sum
      + sum_{i=0..N-1} sum_j s_j ((u_j(k+i) - u_ref_j) / du_j)^2       effort (default s = 0)
      + rho sum_{i=1..N} |max(0, x~(k+i) - 1)|^2 + |max(0, -1 - x~(k+i))|^2   soft state box

With a custom objective (``OcpSpec.objective``, :mod:`nmpcbench.core.objective`) the tracking
sum is replaced by ``sum_{i=0..N-1} l(x(k+i+1), u(k+i), du(k+i), r(k+i+1), p) + m(x(k+N),
r(k+N), p)`` in physical units; ``l`` enters each stage as a function of ``(z_i, w_i)``
through ``x_{i+1} = F(x_i, u_i)`` (as the constraint rows do), ``m`` as a cost of ``z_N``, so
the stage structure stays. The rest of the cost stays. ``Ocp.least_squares`` is then False:
the Gauss-Newton Hessian does not apply, and the controller uses the exact one.

Normalization (so that weights are unit-free numbers): ``e_c`` is the plant's success band of
controlled state c (the plausible box's half-width where the plant gives none), ``du_j`` the
width of the input range ``u_max - u_min``; ``x~`` is the state scaled so that the plant's
plausible box is [-1, 1]. The physical weights are ``Q = q / e^2``, ``R = r / du^2``
(reported by ``NMPC.describe``).

Decision variables, in stage order (the OCP layout HPIPM and fatrop need, also fine for every
other solver), all scaled to O(1) (states by the plausible box, inputs by the input bounds):

    [z_0, w_0, z_1, w_1, ..., z_{N-1}, w_{N-1}, z_N],   z_i = (x(k+i), u(k+i-1)),

with the input rate as the stage decision ``w_i = u_i - u_{i-1}`` and dynamics
``z_{i+1} = (F(x_i, u_{i-1} + w_i, 0), u_{i-1} + w_i)``: the rate cost is then
stage-separable, which HPIPM requires. :class:`.layout.StageLayout` (``Ocp.layout``) names
every position of this vector and of the constraint vector; nothing here computes an index by
hand.

No stabilizer (the plant's ``u_st``, quadrotor Appendix A): with the cost and the bounds on
the total input, writing ``u_i = u_st(x_i, u_{i-1}) + w_i`` is a change of decision variables
that leaves the optimal plan unchanged; tried here, it only added nonlinearity, and away from
feasibility it evaluated the model at inputs outside the bounds (NaN derivatives at stopped
rotors), so IPOPT and SQP failed more often and tracked worse.

Hard bounds: ``u_min <= u_i <= u_max`` are simple bounds on the u-part of z_{i+1} (pulled
inside by ``bound_margin`` times the input range, 1e-6 by default: the quadrotor's rotor speed
``sqrt(s_i)`` has an infinite derivative where a rotor stops, which is exactly at corners of its
input box, and an active-set SQP lands on those corners); an optional
``|u_i - u_{i-1}| <= du_max``. ``z_0`` is fixed by equal bounds to (x_hat(k), u(k-1)). The
state box is soft (an exterior quadratic penalty, no slack variables: the problem keeps its
size and stage structure; violations are of order gradient / rho).

The plant's constraints (:mod:`nmpcbench.core.constraints`: on a state, an output or an
expression ``g(x, u)``, on the path or terminal; :func:`split_constraints`), by
``OcpSpec.constraints``:

- ``"soft"`` (the controller's default): every constraint, hard or soft, as an exact L1
  penalty with slack variables: ``(z_c(x_{i+1}, u_i) - upper_c) / scale_c <= sigma_c,i`` (and
  the same for the lower bound), ``sigma >= 0``, cost ``+ rho_c sum_i sigma_c,i``
  (:func:`slack_penalty`; ``rho_c`` the constraint's own ``weight``, else
  ``constraint_weight``). With rho above the constraint's multiplier the optimum keeps the
  constraint wherever it can be kept (exact penalty), and the NLP stays feasible whatever the
  estimate; a small ``constraint_weight_sq sigma^2`` keeps the QPs strictly convex in the slacks;
- ``"hard"``: every constraint as an NLP constraint: on a state, simple bounds on the x-part of
  ``z_1..z_N``; on an output, ``lower <= z_c(x_{i+1}) <= upper``. An infeasible problem (a
  disturbance or a bad estimate) fails the solve and the controller falls back (:mod:`.chain`);
- ``"as_declared"``: the plant's hard constraints hard, its soft ones soft;
- ``"none"``: ignored.

The slacks are stage decisions beside the rate (``w_i = (Delta u_i, sigma_i)``) and the rows
are stage constraints of ``(z_i, w_i)`` through ``x_{i+1} = F(x_i, u_i)``, placed after each
stage's gap (``[gap_0, rows_0, gap_1, rows_1, ...]``, HPIPM's and fatrop's layout), so the
stage structure stays. A path row of stage i is on ``(x_{i+1}, u_i)``, i = 0..N-1 (the
estimate x_0 is no decision). Terminal constraints on x_N are rows of the last stage, after
its own rows (``ng = [nr, ..., nr, nr + nt, 0]``); a soft one's slack is a stage decision of
every stage, fixed to 0 by its bounds before the last, so that every stage keeps the same size.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from nmpcbench.controllers.nmpc.layout import StageLayout, TreeLayout, indices
from nmpcbench.controllers.nmpc.ocp_constraints import (
    ConstraintSplit,
    constraint_rows,
    slack_penalty,
    split_constraints,
)
from nmpcbench.controllers.nmpc.ocp_cost import objective_stage
from nmpcbench.controllers.nmpc.ocp_scaling import (
    Scaling,
    bound_states,
    cost_scale,
    input_bounds,
    rate_bounds,
    scaling_of,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem
from nmpcbench.core.model import DiscreteModel, Plant
from nmpcbench.core.objective import Objective

#: how the plant's constraints enter the OCP (module docstring)
CONSTRAINT_MODES = ("soft", "hard", "as_declared", "none")


@dataclass(frozen=True, eq=False)
class OcpSpec:
    """What the OCP builder needs, in physical units (filled in by the controller)."""

    horizon: int  # N, the prediction horizon in steps
    q: np.ndarray  # (nc,) unit-free tracking weights
    r: np.ndarray  # (nu,) unit-free input-rate weights
    s_effort: np.ndarray  # (nu,) unit-free effort weights
    u_ref: np.ndarray  # (nu,) input the effort term pulls towards, input units
    box_weight: float  # rho of the soft state box
    bound_margin: float  # fraction of the input range kept free inside each input bound
    du_max: np.ndarray | None  # (nu,) rate bound per step, input units, or None
    constraints: str = "soft"  # how the plant's constraints enter (module docstring)
    constraint_weight: float = 1e4  # rho of the L1 penalty per scale and step
    constraint_weight_sq: float = 1.0  # quadratic slack weight (strict convexity)
    scaling: str = "box"  # decision variables scaled to O(1) ("box") or physical ("none")
    objective: Objective | None = None  # a custom cost instead of tracking (None: tracking)


@dataclass(frozen=True, eq=False)
class Ocp:
    """The built NLP and everything needed to evaluate it fast at each step.

    Attributes:
        nlp: CasADi NLP dict (x: scaled decision vector, p: reference window, f, g).
        layout: where each variable and row sits (:class:`.layout.StageLayout` for this
            module's chain, :class:`.layout.TreeLayout` for a scenario tree); ``nz``,
            ``n_stage`` and ``N`` (the horizon) are its sizes.
        lbx, ubx: scaled simple bounds (z_0 entries are overwritten at every step).
        z0_idx: indices of z_0 in the decision vector.
        u_idx: (N, nu) indices of the planned inputs u_0..u_{N-1} (u-parts of z_1..z_N).
        up_idx: (N + 1, nu) indices of the u-parts of z_0..z_N; w_idx: (N, nu) of the rates
            in w_0..w_{N-1} (the slacks follow them in each w_i).
        lbg, ubg: bounds of the constraint vector (gaps 0; constraint rows -inf..0 or the
            bounds of a hard output constraint).
        shift_idx, shift_keep: warm start by shifting: ``x0 = sol[shift_idx] * shift_keep``.
        shift_g_idx: the same for the constraint multipliers (one block per stage).
        z_scale, z_offset: physical z = z_offset + z_scale * scaled z.
        u_scale, u_offset: the same for u alone.
        structure: the stage sizes ``N, nx, nu, ng`` (HPIPM's and fatrop's options).
        Q, R, S: physical weights (for records).
        residual: the least-squares part of the cost, ``f = ||residual(V, p)||^2 + c' V``
            (the L1 slack penalty is the linear part), an SX of the NLP's ``x`` and ``p``:
            the Gauss-Newton Hessian ``2 J' J`` of :func:`gauss_newton_hessian`.
        least_squares: the cost is that sum of squares plus the linear penalty (False with a
            custom objective: the Gauss-Newton Hessian does not apply).
        n_terminal_rows: rows of the terminal constraints at the end of ``g`` (in the last
            stage, after its own rows).
        slack_weights: the L1 weight rho_c of each slack of a stage, in their order.
        rates, z_nodes: None for this module's single chain of stages; for a scenario tree
            (:mod:`.multistage`) ``rates = (w, to, from)``, index arrays of every node's rate
            and of the u-parts it is the difference of (``v[w] = (v[to] - v[from]) / 2``), and
            ``z_nodes``, per stage the offsets of its nodes' z blocks.
        cost_scale: the largest curvature of the cost's squares in the scaled decision
            variables (tracking ``2 Q_c z_scale_c^2``, rate, effort and slack terms), at
            least 1. ``NMPC.Config.dual_tol = "scaled"`` multiplies SQP's dual tolerance by
            it: a gradient of ``tol * cost_scale`` moves the optimum by about ``tol`` in the
            scaled variables.
    """

    nlp: dict
    layout: StageLayout | TreeLayout
    lbx: np.ndarray
    ubx: np.ndarray
    z0_idx: np.ndarray
    u_idx: np.ndarray
    up_idx: np.ndarray
    w_idx: np.ndarray
    shift_idx: np.ndarray
    shift_keep: np.ndarray
    shift_g_idx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    z_scale: np.ndarray
    z_offset: np.ndarray
    u_scale: np.ndarray
    u_offset: np.ndarray
    structure: dict
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    residual: ca.SX | None = None
    cost_scale: float = 1.0
    least_squares: bool = True
    n_terminal_rows: int = 0
    slack_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rates: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    z_nodes: tuple[np.ndarray, ...] | None = None

    @property
    def N(self) -> int:
        """The prediction horizon in steps."""
        return self.layout.horizon

    @property
    def nz(self) -> int:
        """Size of the augmented state z = (x, u_prev)."""
        return self.layout.nz

    @property
    def n_stage(self) -> int:
        """Size of a stage decision w = (rate, slacks)."""
        return self.layout.n_stage

    @property
    def n_var(self) -> int:
        return self.lbx.size

    def make_consistent(self, v: np.ndarray) -> None:
        """Set the rates of guess ``v`` (in place) to the differences of its inputs, so that
        ``u_i = u_{i-1} + w_i`` holds exactly. These input gaps are linear, so every SQP/IPOPT
        iterate from such a guess keeps them: the model is then only evaluated at inputs
        within the bounds (outside them the quadrotor's rotor speeds have NaN derivatives)."""
        up = v[self.up_idx]
        v[self.w_idx] = (up[1:] - up[:-1]) / 2  # w is scaled by 2 u_scale, z's u by u_scale

    def rate_indices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(w, to, from)``: flat indices of every rate and of the two inputs it differences
        (``v[w] = (v[to] - v[from]) / 2`` is :meth:`make_consistent`); a scenario tree's
        :attr:`rates`, else the chain's from ``w_idx`` and ``up_idx``."""
        if self.rates is not None:
            return self.rates
        return self.w_idx.ravel(), self.up_idx[1:].ravel(), self.up_idx[:-1].ravel()

    def scale_z(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Scaled z from a physical state and input."""
        return (np.concatenate([x, u]) - self.z_offset) / self.z_scale


@dataclass(frozen=True, eq=False)
class _Stage:
    """One stage of the chain as CasADi Functions of the scaled ``(z_i, w_i)`` (the stage
    parts of the module docstring's cost and constraints).

    Attributes:
        dynamics: ``(z_i, w_i) -> (z_{i+1}, rate + effort + slack cost, constraint rows)``.
        dynamics_res: ``(z_i, w_i) ->`` the squares of that cost (least-squares residual).
        terminal_rows: ``(z_{N-1}, w_{N-1}) ->`` the terminal constraint rows on x_N.
        state: ``(z_i, ref_i) ->`` tracking (none with an objective) and soft box on z_i.
        state_res: its residual.
        objective: ``(z_i, w_i, ref_{i+1}) ->`` a custom objective's stage cost, or None.
        terminal_cost: ``(z_N, ref_N) ->`` its terminal cost, or None.
        rows_lb, rows_ub, terminal_lb, terminal_ub: bounds of the rows.
    """

    dynamics: ca.Function
    dynamics_res: ca.Function
    terminal_rows: ca.Function
    state: ca.Function
    state_res: ca.Function
    objective: ca.Function | None
    terminal_cost: ca.Function | None
    rows_lb: np.ndarray
    rows_ub: np.ndarray
    terminal_lb: np.ndarray
    terminal_ub: np.ndarray


def build_ocp(model: DiscreteModel, problem: Problem, spec: OcpSpec) -> Ocp:
    """The multiple-shooting NLP of the module docstring for ``model`` and ``problem``."""
    N = _checked_horizon(spec)
    split = split_constraints(problem, spec)
    sc = scaling_of(problem.plant, spec)
    stage = _stage_functions(model, problem, spec, split, sc)
    layout = StageLayout(horizon=N, nx=model.n, nu=model.nu, n_slack=len(split.soft),
                         n_terminal_slack=len(split.terminal_soft), n_rows=stage.rows_lb.size,
                         n_terminal_rows=stage.terminal_lb.size)
    nlp, residual = _transcribe(layout, stage, len(problem.controlled), bool(split.terminal))
    lbx, ubx = _variable_bounds(layout, spec, sc, split, problem.plant)
    shift_idx, keep = layout.shift()
    u_parts = indices(layout.u(i) for i in range(N + 1))
    return Ocp(
        nlp=nlp, layout=layout, lbx=lbx, ubx=ubx, z0_idx=np.arange(layout.nz),
        u_idx=u_parts[1:], up_idx=u_parts, w_idx=indices(layout.rate(i) for i in range(N)),
        shift_idx=shift_idx, shift_keep=keep, shift_g_idx=layout.shift_rows(),
        lbg=_row_bounds(layout, stage.rows_lb, stage.terminal_lb),
        ubg=_row_bounds(layout, stage.rows_ub, stage.terminal_ub),
        z_scale=sc.z_sc, z_offset=sc.z_off, u_scale=sc.vu_sc, u_offset=sc.vu_off,
        structure=layout.structure(), Q=sc.Q, R=sc.R, S=sc.S, residual=residual,
        cost_scale=cost_scale(spec, sc, np.asarray(problem.controlled), bool(split.slacks)),
        least_squares=spec.objective is None, n_terminal_rows=layout.n_terminal_rows,
        slack_weights=split.weights(spec.constraint_weight),
    )


def _checked_horizon(spec: OcpSpec) -> int:
    """``spec.horizon`` as an int, after the checks of the spec's choices (ConfigError)."""
    N = int(spec.horizon)
    if N < 1:
        raise ConfigError(f"nmpc: horizon = {N} must be >= 1 step")
    if spec.constraints not in CONSTRAINT_MODES:
        raise ConfigError(f"nmpc: constraints = {spec.constraints!r}; use one of "
                          f"{CONSTRAINT_MODES}")
    return N


def _stage_functions(model: DiscreteModel, problem: Problem, spec: OcpSpec,
                     split: ConstraintSplit, sc: Scaling) -> _Stage:
    """The Functions of :class:`_Stage` (scaled in, scaled out), mapped over the horizon by
    :func:`_transcribe`."""
    n, nu, plant = model.n, model.nu, problem.plant
    zs = ca.SX.sym("z", n + nu)
    ws = ca.SX.sym("w", nu + len(split.slacks))
    z = sc.z_off + sc.z_sc * zs
    x, u_prev = z[:n], z[n:]
    u = u_prev + 2 * sc.vu_sc * ws[:nu]  # w scaled by the input range
    x_next = model.F(x, u, ca.DM.zeros(model.nw))
    z_next = (ca.vertcat(x_next, u) - sc.z_off) / sc.z_sc
    sigma, n_soft = ws[nu:], len(split.soft)
    cost, res = _rate_cost(spec, split, sc, u, u_prev, sigma)
    rows, rows_lb, rows_ub = constraint_rows(plant, list(split.rows), list(split.soft), x_next,
                                             sigma[:n_soft], spec, u)
    dynamics = ca.Function("nmpc_stage", [zs, ws], [z_next, cost, rows])
    dynamics_res = ca.Function("nmpc_stage_res", [zs, ws], [res])
    rows_t, terminal_lb, terminal_ub = constraint_rows(
        plant, list(split.terminal), list(split.terminal_soft), x_next, sigma[n_soft:], spec,
        None)
    terminal_rows = ca.Function("nmpc_terminal_rows", [zs, ws], [rows_t])
    ref = ca.SX.sym("ref", len(problem.controlled))
    state, state_res = _state_cost(problem, spec, sc, zs, ref)
    objective = terminal_cost = None
    if spec.objective is not None:  # its stage cost on (z_i, w_i) through x_{i+1} = F(...)
        objective, terminal_cost = _objective_functions(problem, spec, sc, (zs, ws, ref),
                                                        (x_next, u, u_prev))
    return _Stage(dynamics=dynamics, dynamics_res=dynamics_res, terminal_rows=terminal_rows,
                  state=state, state_res=state_res, objective=objective,
                  terminal_cost=terminal_cost, rows_lb=rows_lb, rows_ub=rows_ub,
                  terminal_lb=terminal_lb, terminal_ub=terminal_ub)


def _rate_cost(spec: OcpSpec, split: ConstraintSplit, sc: Scaling, u: ca.SX, u_prev: ca.SX,
               sigma: ca.SX) -> tuple[ca.SX, ca.SX]:
    """A stage's input-rate, effort and slack cost and its squares (the residual)."""
    du = (u - u_prev) / sc.du_c
    eff = (u - spec.u_ref) / sc.du_c
    cost = ca.sumsqr(np.sqrt(spec.r) * du) + ca.sumsqr(np.sqrt(spec.s_effort) * eff)
    res = [np.sqrt(spec.r) * du, np.sqrt(spec.s_effort) * eff]  # cost's squares
    if split.slacks:  # exact L1 penalty of the slacks (+ a small quadratic term)
        cost += slack_penalty(spec, split, sigma)
        res.append(np.sqrt(spec.constraint_weight_sq) * sigma)
    return cost, ca.vertcat(*res)


def _state_cost(problem: Problem, spec: OcpSpec, sc: Scaling, zs: ca.SX,
                ref: ca.SX) -> tuple[ca.Function, ca.Function]:
    """Tracking (none with an objective) and the soft box on a z_i (scaled states), the
    reference as a parameter, and its residual."""
    idx = np.asarray(problem.controlled)
    n = sc.x_off.size
    xt = zs[:n]
    xb = xt if spec.scaling == "box" else (sc.vx_off + sc.vx_sc * xt - sc.x_off) / sc.x_sc
    track_res = (np.sqrt(sc.Q) * (ref - (sc.vx_off[idx] + sc.vx_sc[idx] * xt[idx.tolist()]))
                 if spec.objective is None else ca.SX.zeros(0, 1))
    track = ca.sumsqr(track_res)
    box = ca.sumsqr(ca.fmax(0, xb - 1)) + ca.sumsqr(ca.fmax(0, -1 - xb))
    state = ca.Function("nmpc_track", [zs, ref], [track + spec.box_weight * box])
    rho_b = np.sqrt(spec.box_weight)
    state_res = ca.Function("nmpc_track_res", [zs, ref], [ca.vertcat(
        track_res, rho_b * ca.fmax(0, xb - 1), rho_b * ca.fmax(0, -1 - xb))])
    return state, state_res


def _objective_functions(problem: Problem, spec: OcpSpec, sc: Scaling,
                         symbols: tuple[ca.SX, ca.SX, ca.SX],
                         stage: tuple[ca.SX, ca.SX, ca.SX]) -> tuple[ca.Function, ca.Function]:
    """A custom objective's stage cost as a Function of ``(z_i, w_i, ref)`` and its terminal
    cost of ``(z_N, ref)``; ``stage`` holds ``x_{i+1}, u_i, u_{i-1}`` of ``(z_i, w_i)``."""
    obj, plant = spec.objective, problem.plant
    assert obj is not None
    zs, ws, ref = symbols
    x_next, u, u_prev = stage
    stage_cost = ca.Function("nmpc_objective", [zs, ws, ref], [objective_stage(
        obj, problem, x_next, u, u_prev, ref)])
    x_end = ca.SX.sym("x_end", zs.numel())
    terminal = ca.Function("nmpc_terminal_cost", [x_end, ref], [obj.terminal_cost(
        plant, (sc.z_off + sc.z_sc * x_end)[:sc.x_off.size], ref, tuple(problem.controlled))])
    return stage_cost, terminal


def _transcribe(layout: StageLayout, stage: _Stage, nc: int,
                has_terminal: bool) -> tuple[dict, ca.SX]:
    """The NLP over the decision vector of ``layout`` (cost, gaps and rows stage by stage)
    and the least-squares residual."""
    N = layout.horizon
    V = ca.SX.sym("V", layout.n_var)
    Z = [V[layout.z(i)] for i in range(N + 1)]
    W = [V[layout.w(i)] for i in range(N)]
    P = ca.SX.sym("ref_window", nc, N)  # reference at k+1..k+N
    J, g, res = 0, [], []
    for i in range(N):
        zn, li, ri = stage.dynamics(Z[i], W[i])
        g.append(Z[i + 1] - zn)  # gap constraint z_{i+1} - phi(z_i, w_i) = 0 (HPIPM's +I)
        g.append(ri)  # the stage's constraint rows, after its gap
        J += li + stage.state(Z[i + 1], P[:, i])
        if stage.objective is not None:
            J += stage.objective(Z[i], W[i], P[:, i])
        res += [stage.dynamics_res(Z[i], W[i]), stage.state_res(Z[i + 1], P[:, i])]
    if has_terminal:  # the terminal rows: the last stage's, after its own rows
        g.append(stage.terminal_rows(Z[N - 1], W[N - 1]))
    if stage.terminal_cost is not None:
        J += stage.terminal_cost(Z[N], P[:, N - 1])
    return {"x": V, "p": ca.vec(P), "f": J, "g": ca.vertcat(*g)}, ca.vertcat(*res)


def _row_bounds(layout: StageLayout, rows: np.ndarray, terminal: np.ndarray) -> np.ndarray:
    """One side of the constraint vector's bounds: gaps 0, then each stage's rows."""
    return np.concatenate([np.tile(np.concatenate([np.zeros(layout.nz), rows]),
                                   layout.horizon), terminal])


def _variable_bounds(layout: StageLayout, spec: OcpSpec, sc: Scaling, split: ConstraintSplit,
                     plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """Scaled simple bounds: inputs of z_1..z_N, rates (``du_max``), slacks >= 0 (the terminal
    ones 0 before the last stage) and the hard state constraints on x_1..x_N."""
    N = layout.horizon
    lbx, ubx = np.full(layout.n_var, -np.inf), np.full(layout.n_var, np.inf)
    u_lo, u_hi = input_bounds(spec, sc)
    for i in range(1, N + 1):  # u_min <= u_{i-1} <= u_max (scaled), see bound_margin
        lbx[layout.u(i)], ubx[layout.u(i)] = u_lo, u_hi
    rate = rate_bounds(spec, sc)
    for i in range(N if rate is not None else 0):
        lbx[layout.rate(i)], ubx[layout.rate(i)] = rate
    for i in range(N):
        lbx[layout.slacks(i)] = 0.0
    ubx[layout.fixed_terminal_slacks()] = 0.0  # terminal slacks: only the last stage's free
    bound_states(lbx, ubx, (layout.x(i).start for i in range(1, N + 1)), split.simple, plant,
                 sc)
    return lbx, ubx


def gauss_newton_hessian(ocp: Ocp) -> ca.Function:
    """The Gauss-Newton Hessian of the Lagrangian as an ``nlpsol`` ``hess_lag`` Function
    ``(x, p, lam_f, lam_g) -> triu(lam_f 2 J' J)``, ``J`` the Jacobian of ``ocp.residual``.

    The cost is ``||residual||^2`` plus a linear term, and every residual is linear in the
    scaled decision variables but the soft box's ``max(0, .)`` (piecewise linear), so this is
    the exact Hessian of the cost; what it leaves out is the curvature of the dynamics and of
    the constraint rows (their multipliers' term). It is positive semi-definite, constant
    between changes of the soft box's active set, and block-diagonal by stage (each residual
    depends on one stage's variables), so every QP of the SQP is convex with the stage
    structure."""
    V, P = ocp.nlp["x"], ocp.nlp["p"]
    Jr = ca.jacobian(ocp.residual, V)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", ocp.lbg.size)
    H = ca.triu(lam_f * 2 * ca.mtimes(Jr.T, Jr))
    return ca.Function("nlp_hess_l", [V, P, lam_f, lam_g], [H],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


@dataclass(frozen=True, eq=False)
class Screen:
    """The OCP without the plant's constraints, and how its solution maps into the full one.

    Where the plan of the reduced problem (the same cost, dynamics and input bounds, no
    constraint rows, no slacks) satisfies every constraint of the full problem, it is also a
    KKT point of the full problem: its constraint rows are inactive (zero multipliers), and
    with the slacks at zero the L1 penalty's gradient rho >= 0 is a valid multiplier of the
    bound ``sigma >= 0``. So the full problem only needs solving when the reduced plan violates
    a constraint (``NMPC.Config.screening``).

    Attributes:
        ocp: the reduced problem (``constraints = "none"``).
        var_idx: index in the full decision vector of each reduced variable.
        g_idx: index in the full constraint vector of each reduced constraint (the gaps).
        slack_idx: indices of the slacks in the full decision vector (zero in a lifted plan).
        slack_lam: their bound multipliers in a lifted plan (``-rho_c`` of each slack,
            CasADi's sign).
        violation: ``V_reduced -> v``, the largest violation, in the scaled units of the rows
            and bounds, of the full problem's constraint rows and of its bounds that are tighter
            than the reduced problem's (hard state constraints as simple bounds), at the plan
            lifted with zero slacks (v <= 0: every constraint kept, by -v).
    """

    ocp: Ocp
    var_idx: np.ndarray
    g_idx: np.ndarray
    slack_idx: np.ndarray
    slack_lam: np.ndarray
    violation: ca.Function


def build_screen(model: DiscreteModel, problem: Problem, spec: OcpSpec, full: Ocp) -> Screen | None:
    """The reduced problem of :class:`Screen` beside ``full``; None where ``full`` has no
    constraint of the plant in it (then there is nothing to screen)."""
    if spec.constraints == "none" or not problem.plant.constraints:
        return None
    red = build_ocp(model, problem, replace(spec, constraints="none"))
    assert isinstance(full.layout, StageLayout) and isinstance(red.layout, StageLayout)
    var_idx, g_idx = red.layout.embedding(full.layout)
    slack_idx = np.setdiff1d(np.arange(full.n_var), var_idx)
    row_idx = np.setdiff1d(np.arange(full.lbg.size), g_idx)
    Vr = ca.SX.sym("V_reduced", red.n_var)
    Vf = ca.SX.zeros(full.n_var)  # the lifted plan: slacks 0
    for j, i in enumerate(var_idx):
        Vf[int(i)] = Vr[j]
    g = ca.substitute(full.nlp["g"], full.nlp["x"], Vf)
    terms = _row_violations(full, g, row_idx) + _bound_violations(full, red, Vr, var_idx)
    v = ca.mmax(ca.vertcat(*terms)) if terms else ca.SX(-np.inf)
    return Screen(ocp=red, var_idx=var_idx, g_idx=g_idx, slack_idx=slack_idx,
                  slack_lam=np.tile(-full.slack_weights, full.N),
                  violation=ca.Function("nmpc_violation", [Vr], [v]))


def _row_violations(full: Ocp, g: ca.SX, row_idx: np.ndarray) -> list[ca.SX]:
    """The violations of the full problem's constraint rows (finite sides) at ``g``."""
    terms = []
    for i in row_idx:
        if np.isfinite(full.ubg[i]):
            terms.append(g[int(i)] - full.ubg[i])
        if np.isfinite(full.lbg[i]):
            terms.append(full.lbg[i] - g[int(i)])
    return terms


def _bound_violations(full: Ocp, red: Ocp, Vr: ca.SX, var_idx: np.ndarray) -> list[ca.SX]:
    """The violations of the full problem's bounds that are tighter than the reduced one's."""
    terms = []
    for j, i in enumerate(var_idx):
        if full.ubx[i] < red.ubx[j]:
            terms.append(Vr[j] - full.ubx[i])
        if full.lbx[i] > red.lbx[j]:
            terms.append(full.lbx[i] - Vr[j])
    return terms
