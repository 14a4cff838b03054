"""Multi-stage robust NMPC: do-mpc's scenario tree over uncertain plant parameters.

``NMPC.Config.robust = { parameters = { alpha = [1.0, 1.05, 0.95], beta = [1.0, 1.1, 0.9] },
horizon = 1 }`` (Lucia, Finkler and Engell 2013; do-mpc's ``MPC.set_uncertainty_values`` and
``n_robust``): every combination of the listed values is a scenario (3 x 3 = 9 here, the first
values of every list the nominal one, as in do-mpc); the tree branches into all combinations at
each of the first ``horizon`` stages (``M ** horizon`` scenarios) and each scenario keeps the
combination of its last branching to the end of the prediction horizon.

Non-anticipativity: a decision is a node's, and a node is shared by every scenario that has the
same past, so up to the robust horizon the inputs cannot depend on the realization they cannot
know yet. In particular u(k), the applied input, is the root's one decision. Beyond the robust
horizon every scenario has its own inputs (it is assumed to know its parameters by then).

The problem is the nominal OCP of :mod:`.ocp` (the same scaling, cost terms, rate decisions
``w = u_i - u_{i-1}``, constraint treatment and soft box) written over the tree's nodes:

- the node ``(k, c)`` (stage k, index c of ``M ** min(k, horizon)``) holds ``z = (x, u_prev)``,
  for k >= 1 the slacks of its soft constraints, for k < N its rate ``w``; its parent is
  ``c // M`` when stage k - 1 branches, else ``c``; the edge into it uses combination ``c % M``
  (do-mpc's ``child_scenario`` and ``branch_offset``); :class:`.layout.Tree` is this
  topology and :class:`.layout.TreeLayout` (``Ocp.layout``) names every node's positions;
- cost: tracking and input-rate terms weighted by ``1 / (nodes at that stage)`` (equal
  scenario probabilities: the expected cost, do-mpc's ``omega``); the penalties of the
  constraints (L1 slacks, the soft box) are every node's in full, as do-mpc's soft-constraint
  penalty: a violation in one scenario costs what it costs in the nominal problem;
- the plan (for the controller's fallback and the records) is the nominal scenario's path
  (nodes ``(k, 0)``); the warm start shifts every node's path by one stage.

Not on the tree (refused at build, one line): a custom ``objective`` (the expected cost is the
tracking form's) and terminal constraints; path constraints, hard or soft with their own
weights, enter every node as in the nominal OCP.

The scenario models: the plant's module builds the plant once per combination with those
parameter values (the route by which model mismatch builds a true plant,
:mod:`nmpcbench.core.mismatch`), and each is discretized like the controller's own model
(same dt, method and substeps): the framework names no plant, and any plant whose physical
parameters are in ``Plant.params`` works. All are built once, in ``NMPC.build``.

Solver: the tree breaks the stage structure that HPIPM and fatrop need. ``robust.solver =
"sqp"`` (default): CasADi's ``sqpmethod`` with the Gauss-Newton Hessian of
:func:`.ocp.gauss_newton_hessian` (positive semi-definite, so every QP is convex) and the sparse
active-set QP solver ``qrqp``, the IPOPT retry behind it; ``"ipopt"``: interior point with the
exact Hessian (sparse MUMPS). Why SQP: on do-mpc's CSTR (9 scenarios, N = 20,
``studies/dompc_cstr.toml``, measured on a loaded machine) both reach the same closed loop
(within 4e-4 K in T at tol = 1e-9) and SQP takes 4 iterations and ~45 ms CPU per step where
IPOPT takes 22-25 iterations and ~550 ms (most of it in the exact Hessian of the 180 RK4
edges). The chain (:mod:`.chain`) is the nominal one; screening is not used (its reduced
problem is the nominal layout's).

Tolerance: do-mpc's cost weighs the jacket heat Q_K very little, so its optimum is flat in Q_K
and the solver's tolerance moves the plan: at the default ``tol = 1e-6`` the SQP and IPOPT
closed loops ended 0.25 K apart in T; the study sets ``tol = 1e-8`` (do-mpc's IPOPT default).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import casadi as ca
import numpy as np

from nmpcbench.controllers.nmpc.layout import Tree, TreeLayout
from nmpcbench.controllers.nmpc.ocp import Ocp, OcpSpec
from nmpcbench.controllers.nmpc.ocp_constraints import (
    ConstraintSplit,
    constraint_rows,
    slack_penalty,
    split_constraints,
)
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
from nmpcbench.plugins import registry
from nmpcbench.plugins.params import suggest

#: the keys of ``NMPC.Config.robust``
KEYS = ("parameters", "horizon", "solver")
SOLVERS = ("ipopt", "sqp")
#: most scenarios a tree may have (M ** horizon): beyond it the NLP outgrows a control step
MAX_SCENARIOS = 512
_WHO = "nmpc: robust"


@dataclass(frozen=True)
class Robust:
    """The parsed ``robust`` option (module docstring).

    Attributes:
        parameters: plant parameter -> its values (the first the nominal one), in the
            parameter's unit.
        horizon: the robust horizon in steps (stages that branch), 1 <= horizon <= N.
        solver: ``"sqp"`` (Gauss-Newton, qrqp) or ``"ipopt"`` (module docstring).
    """

    parameters: tuple[tuple[str, tuple[float, ...]], ...]
    horizon: int = 1
    solver: str = "sqp"

    @staticmethod
    def parse(raw: Any) -> Robust:
        """``robust`` as given in a study or ``Config`` -> Robust, or a one-line ConfigError."""
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{_WHO} = {raw!r}: give a table such as robust = {{ parameters "
                              "= { alpha = [1.0, 1.05, 0.95] }, horizon = 1 }")
        unknown = [k for k in raw if k not in KEYS]
        if unknown:
            raise ConfigError(f"{_WHO}.{unknown[0]}: unknown key{suggest(unknown[0], list(KEYS))}"
                              f"; use {list(KEYS)}")
        rob = Robust(_parse_parameters(raw.get("parameters")),
                     _parse_horizon(raw.get("horizon", 1)), _parse_solver(raw.get("solver", "sqp")))
        if rob.n_scenarios > MAX_SCENARIOS:
            raise ConfigError(f"{_WHO}: {rob.n_combinations} combinations over a robust horizon "
                              f"of {rob.horizon} make {rob.n_scenarios} scenarios, more than "
                              f"{MAX_SCENARIOS}; shorten the horizon or the value lists")
        return rob

    @property
    def n_combinations(self) -> int:
        return math.prod(len(v) for _, v in self.parameters)

    @property
    def n_scenarios(self) -> int:
        return self.n_combinations ** self.horizon

    def combinations(self) -> list[dict[str, float]]:
        """Every combination of the values (``itertools.product`` order, as do-mpc: the
        first is the nominal one)."""
        names = [n for n, _ in self.parameters]
        return [dict(zip(names, combo, strict=True))
                for combo in itertools.product(*(v for _, v in self.parameters))]

    def check(self, plant: Plant, N: int) -> None:
        """Every name is a real-valued parameter of ``plant``; the robust horizon fits ``N``."""
        names = sorted(plant.params)
        for name, _ in self.parameters:
            if name not in plant.params:
                raise ConfigError(f"{_WHO}.parameters.{name}: plant {plant.name} has no "
                                  f"parameter {name!r}{suggest(name, names)}; its parameters "
                                  f"are {names}")
            v = plant.params[name]
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ConfigError(f"{_WHO}.parameters.{name}: {name} = {v!r} is not a "
                                  "real-valued parameter")
        if self.horizon > N:
            raise ConfigError(f"{_WHO}.horizon = {self.horizon} exceeds the prediction horizon "
                              f"N = {N}; give 1..{N}")


def _parse_parameters(params: Any) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """``robust.parameters``: name -> a non-empty list of finite numbers (or one number)."""
    if not isinstance(params, Mapping) or not params:
        raise ConfigError(f"{_WHO}.parameters = {params!r}: name at least one uncertain "
                          "parameter and its values, e.g. { alpha = [1.0, 1.05, 0.95] }")
    parsed = []
    for name, values in params.items():
        vals = [values] if isinstance(values, int | float) else values
        if not isinstance(vals, list | tuple) or not vals or not all(map(_is_real, vals)):
            raise ConfigError(f"{_WHO}.parameters.{name} = {values!r}: give a non-empty "
                              "list of finite numbers (the nominal value first)")
        parsed.append((str(name), tuple(float(v) for v in vals)))
    return tuple(parsed)


def _is_real(v: Any) -> bool:
    """A finite int or float (not a bool)."""
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)


def _parse_horizon(horizon: Any) -> int:
    """``robust.horizon``: an int >= 1."""
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ConfigError(f"{_WHO}.horizon = {horizon!r}: give the robust horizon, an "
                          "integer >= 1 (stages whose inputs are shared by all scenarios)")
    return horizon


def _parse_solver(solver: Any) -> str:
    """``robust.solver``: one of :data:`SOLVERS`."""
    if solver not in SOLVERS:
        raise ConfigError(f"{_WHO}.solver = {solver!r}: use one of {list(SOLVERS)} (the "
                          "scenario tree has no stage structure for hpipm or fatrop)")
    return solver


def scenario_models(problem: Problem, robust: Robust) -> list[DiscreteModel]:
    """One discrete model per combination (module docstring): the plant rebuilt by its
    module with the combination's parameters, discretized like ``problem.model``."""
    plant, model = problem.plant, problem.model
    out = []
    for combo in robust.combinations():
        try:
            rebuilt = registry.create_plant(plant.name, plant.case, plant.process_noise.kind,
                                            **{**plant.params, **combo})
        except ConfigError as exc:
            raise ConfigError(f"{_WHO}: plant {plant.name} with {combo}: {exc}") from None
        scen = replace(plant, f=rebuilt.f, params=rebuilt.params, _cache={})
        out.append(scen.discretize(model.dt, model.method, model.substeps, **model.options))
    return out


@dataclass(frozen=True, eq=False)
class _NodeFunctions:
    """The tree's pieces as CasADi Functions of a node's scaled variables.

    Attributes:
        edges: per combination m, ``(z, w) -> z_child`` with combination m's model.
        rate: ``(z, w) -> (rate + effort cost, its residual)`` of a non-terminal node.
        node: ``(z, sigma, ref) -> (tracking cost, its residual, penalties, their residual,
            constraint rows)`` of a node k >= 1 (rows on its state and the input that led to
            it).
        rows_lb, rows_ub: bounds of the rows.
    """

    edges: list[ca.Function]
    rate: ca.Function
    node: ca.Function
    rows_lb: np.ndarray
    rows_ub: np.ndarray


def build_multistage(models: Sequence[DiscreteModel], problem: Problem, spec: OcpSpec,
                     robust: Robust) -> Ocp:
    """The scenario-tree NLP of the module docstring; ``models[m]`` predicts with combination
    m. The result's layout fields have the meaning of :class:`.ocp.Ocp` (``u_idx``,
    ``up_idx``, ``w_idx``: the nominal scenario's path; ``rates``: every node's)."""
    plant, model, N = problem.plant, models[0], int(spec.horizon)
    robust.check(plant, N)
    split = _tree_constraints(problem, spec)
    sc = scaling_of(plant, spec)
    fns = _node_functions(models, problem, spec, split, sc)
    layout = TreeLayout(Tree(len(models), robust.horizon, N), nx=model.n, nu=model.nu,
                        n_slack=len(split.soft), n_rows=fns.rows_lb.size)
    nlp, residual = _transcribe_tree(layout, fns, len(problem.controlled))
    n_blocks = len(layout.nodes(range(1, N + 1)))
    lbx, ubx = _tree_bounds(layout, spec, sc, split, plant)
    shift_idx, keep, shift_g = layout.shift()
    up_idx = layout.nominal_inputs()
    return Ocp(
        nlp=nlp, layout=layout, lbx=lbx, ubx=ubx, z0_idx=np.arange(layout.nz),
        u_idx=up_idx[1:], up_idx=up_idx, w_idx=layout.nominal_rates(), shift_idx=shift_idx,
        shift_keep=keep, shift_g_idx=shift_g,
        lbg=np.tile(np.concatenate([np.zeros(layout.nz), fns.rows_lb]), n_blocks),
        ubg=np.tile(np.concatenate([np.zeros(layout.nz), fns.rows_ub]), n_blocks),
        z_scale=sc.z_sc, z_offset=sc.z_off, u_scale=sc.vu_sc, u_offset=sc.vu_off,
        structure={}, Q=sc.Q, R=sc.R, S=sc.S, residual=residual,
        cost_scale=cost_scale(spec, sc, np.asarray(problem.controlled), bool(split.soft)),
        rates=layout.rates(), z_nodes=layout.z_nodes(),
        slack_weights=split.weights(spec.constraint_weight),
    )


def _tree_constraints(problem: Problem, spec: OcpSpec) -> ConstraintSplit:
    """The plant's constraints on the tree; a ConfigError for what the tree does not take (a
    custom objective, terminal constraints)."""
    if spec.objective is not None:
        raise ConfigError("nmpc: robust (multi-stage) takes the tracking objective only; drop "
                          "`objective` or `robust`")
    split = split_constraints(problem, spec)
    if split.terminal:
        raise ConfigError(f"nmpc: robust (multi-stage) has no terminal constraints; "
                          f"{[c.key for c in split.terminal]} need the nominal NMPC")
    return split


def _node_functions(models: Sequence[DiscreteModel], problem: Problem, spec: OcpSpec,
                    split: ConstraintSplit, sc: Scaling) -> _NodeFunctions:
    """One edge per combination, one rate term, one node's cost and rows (the nominal OCP's
    terms, :mod:`.ocp`)."""
    n, nu, plant = models[0].n, models[0].nu, problem.plant
    zs, ws, sig, ref = (ca.SX.sym("z", n + nu), ca.SX.sym("w", nu),
                        ca.SX.sym("sigma", len(split.soft)),
                        ca.SX.sym("ref", len(problem.controlled)))
    z = sc.z_off + sc.z_sc * zs
    x, u_prev = z[:n], z[n:]
    u = u_prev + 2 * sc.vu_sc * ws
    edges = [ca.Function(f"ms_edge{m}", [zs, ws], [(ca.vertcat(
        mod.F(x, u, ca.DM.zeros(mod.nw)), u) - sc.z_off) / sc.z_sc])
        for m, mod in enumerate(models)]
    du, eff = (u - u_prev) / sc.du_c, (u - spec.u_ref) / sc.du_c
    res_rate = ca.vertcat(np.sqrt(spec.r) * du, np.sqrt(spec.s_effort) * eff)
    rate = ca.Function("ms_rate", [zs, ws], [ca.sumsqr(res_rate), res_rate])
    xb = zs[:n] if spec.scaling == "box" else (x - sc.x_off) / sc.x_sc
    res_track = np.sqrt(sc.Q) * (ref - x[np.asarray(problem.controlled).tolist()])
    res_box = np.sqrt(spec.box_weight) * ca.vertcat(ca.fmax(0, xb - 1), ca.fmax(0, -1 - xb))
    pen = ca.sumsqr(res_box)
    if split.soft:  # the exact L1 penalty, a weight per constraint (as the nominal OCP's)
        pen += slack_penalty(spec, split, sig)
    # path rows on the node's state and the input that led to it (z = (x, u_prev))
    rows, rows_lb, rows_ub = constraint_rows(plant, list(split.rows), list(split.soft), x, sig,
                                             spec, u_prev)
    node = ca.Function("ms_node", [zs, sig, ref],
                       [ca.sumsqr(res_track), res_track, pen,
                        ca.vertcat(res_box, np.sqrt(spec.constraint_weight_sq) * sig), rows])
    return _NodeFunctions(edges=edges, rate=rate, node=node, rows_lb=rows_lb, rows_ub=rows_ub)


def _transcribe_tree(layout: TreeLayout, fns: _NodeFunctions, nc: int) -> tuple[dict, ca.SX]:
    """The NLP over the tree's decision vector and its least-squares residual: the rates of
    the non-terminal nodes, then node by node the gap of its edge, its rows and its cost, the
    expected costs weighted by ``1 / (nodes at that stage)``."""
    tree, N = layout.tree, layout.horizon
    V = ca.SX.sym("V", layout.n_var)
    P = ca.SX.sym("ref_window", nc, N)
    J, g, res = 0, [], []
    for k, j in layout.nodes(range(N)):  # the rate of every non-terminal node
        omega = 1.0 / tree.nodes(k)
        lr, rr = fns.rate(V[layout.z(k, j)], V[layout.rate(k, j)])
        J += omega * lr
        res.append(np.sqrt(omega) * rr)
    for k, c in layout.nodes(range(1, N + 1)):  # each node: its edge's gap, rows and cost
        omega, p = 1.0 / tree.nodes(k), tree.parent(k, c)
        zc = V[layout.z(k, c)]
        g.append(zc - fns.edges[c % tree.M](V[layout.z(k - 1, p)], V[layout.rate(k - 1, p)]))
        lt, rt, pc, rp, ri = fns.node(zc, V[layout.slack(k, c)], P[:, k - 1])
        g.append(ri)
        J += omega * lt + pc
        res += [np.sqrt(omega) * rt, rp]
    return {"x": V, "p": ca.vec(P), "f": J, "g": ca.vertcat(*g)}, ca.vertcat(*res)


def _tree_bounds(layout: TreeLayout, spec: OcpSpec, sc: Scaling, split: ConstraintSplit,
                 plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """Scaled simple bounds, as the nominal OCP's: inputs and slacks of every node k >= 1, the
    hard state constraints on its state, the rates (``du_max``) of the nodes k < N."""
    lbx, ubx = np.full(layout.n_var, -np.inf), np.full(layout.n_var, np.inf)
    u_lo, u_hi = input_bounds(spec, sc)
    later = layout.nodes(range(1, layout.horizon + 1))
    for k, c in later:
        lbx[layout.u(k, c)], ubx[layout.u(k, c)] = u_lo, u_hi
        lbx[layout.slack(k, c)] = 0.0
    bound_states(lbx, ubx, (layout.x(k, c).start for k, c in later), split.simple, plant, sc)
    rate = rate_bounds(spec, sc)
    for k, j in layout.nodes(range(layout.horizon)) if rate is not None else ():
        lbx[layout.rate(k, j)], ubx[layout.rate(k, j)] = rate
    return lbx, ubx


def cold_guess(ocp: Ocp, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The scaled decision vector holding state ``x`` and input ``u`` at every node (rates
    and slacks zero)."""
    layout = ocp.layout
    assert isinstance(layout, TreeLayout)
    v = np.zeros(ocp.n_var)
    z = ocp.scale_z(np.asarray(x, float), np.asarray(u, float))
    for k, c in layout.nodes():
        v[layout.z(k, c)] = z
    return v


def stage_inputs(ocp: Ocp, v: np.ndarray, k: int) -> np.ndarray:
    """The inputs u(k) of every scenario, physical units, shape (nodes at stage k + 1, nu):
    the u-parts of the nodes at stage k + 1 of the scaled decision vector ``v``. Up to the
    robust horizon, rows of one parent are equal (non-anticipativity); u(0) is one row
    repeated."""
    layout = ocp.layout
    assert isinstance(layout, TreeLayout)
    return ocp.u_offset + ocp.u_scale * np.array([v[layout.u(k1, c)]
                                                  for k1, c in layout.nodes([k + 1])])
