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
  (do-mpc's ``child_scenario`` and ``branch_offset``);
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

from nmpcbench.controllers.nmpc.ocp import Ocp, OcpSpec
from nmpcbench.controllers.nmpc.ocp_constraints import (
    constraint_rows,
    slack_penalty,
    split_constraints,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem
from nmpcbench.core.model import DiscreteModel, Plant
from nmpcbench.plugins import registry
from nmpcbench.plugins.params import suggest
from nmpcbench.plugins.weights import error_scale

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
        hint = ("give a table such as robust = { parameters = { alpha = [1.0, 1.05, 0.95] }, "
                "horizon = 1 }")
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{_WHO} = {raw!r}: {hint}")
        unknown = [k for k in raw if k not in KEYS]
        if unknown:
            raise ConfigError(f"{_WHO}.{unknown[0]}: unknown key{suggest(unknown[0], list(KEYS))}"
                              f"; use {list(KEYS)}")
        params = raw.get("parameters")
        if not isinstance(params, Mapping) or not params:
            raise ConfigError(f"{_WHO}.parameters = {params!r}: name at least one uncertain "
                              "parameter and its values, e.g. { alpha = [1.0, 1.05, 0.95] }")
        parsed = []
        for name, values in params.items():
            vals = [values] if isinstance(values, int | float) else values
            if (not isinstance(vals, list | tuple) or not vals or any(
                    isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
                    for v in vals)):
                raise ConfigError(f"{_WHO}.parameters.{name} = {values!r}: give a non-empty "
                                  "list of finite numbers (the nominal value first)")
            parsed.append((str(name), tuple(float(v) for v in vals)))
        horizon = raw.get("horizon", 1)
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ConfigError(f"{_WHO}.horizon = {horizon!r}: give the robust horizon, an "
                              "integer >= 1 (stages whose inputs are shared by all scenarios)")
        solver = raw.get("solver", "sqp")
        if solver not in SOLVERS:
            raise ConfigError(f"{_WHO}.solver = {solver!r}: use one of {list(SOLVERS)} (the "
                              "scenario tree has no stage structure for hpipm or fatrop)")
        rob = Robust(tuple(parsed), horizon, solver)
        if rob.n_scenarios > MAX_SCENARIOS:
            raise ConfigError(f"{_WHO}: {rob.n_combinations} combinations over a robust horizon "
                              f"of {horizon} make {rob.n_scenarios} scenarios, more than "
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


@dataclass(frozen=True)
class Tree:
    """do-mpc's scenario tree: ``M`` combinations branching at stages ``0..h-1`` of ``N``."""

    M: int
    h: int
    N: int

    def nodes(self, k: int) -> int:
        """Nodes at stage k (0..N)."""
        return self.M ** min(k, self.h)

    def parent(self, k: int, c: int) -> int:
        """The parent (at stage k - 1) of node c at stage k >= 1."""
        return c // self.M if k - 1 < self.h else c

    def first_child(self, k: int, j: int) -> int:
        """The first child (at stage k + 1) of node j at stage k < N."""
        return j * self.M if k < self.h else j


def build_multistage(models: Sequence[DiscreteModel], problem: Problem, spec: OcpSpec,
                     robust: Robust) -> Ocp:
    """The scenario-tree NLP of the module docstring; ``models[m]`` predicts with combination
    m. The result's layout fields have the meaning of :class:`.ocp.Ocp` (``u_idx``,
    ``up_idx``, ``w_idx``: the nominal scenario's path; ``rates``: every node's)."""
    plant, model = problem.plant, models[0]
    n, s, N = model.n, model.s, int(spec.horizon)
    robust.check(plant, N)
    tree = Tree(len(models), robust.horizon, N)
    idx = np.asarray(problem.controlled)
    nc = idx.size
    if spec.objective is not None:
        raise ConfigError("nmpc: robust (multi-stage) takes the tracking objective only; drop "
                          "`objective` or `robust`")
    split = split_constraints(problem, spec)
    if split.terminal:
        raise ConfigError(f"nmpc: robust (multi-stage) has no terminal constraints; "
                          f"{[c.key for c in split.terminal]} need the nominal NMPC")
    simple, rows_c, soft = list(split.simple), list(split.rows), list(split.soft)
    nz, nsig = n + s, len(soft)

    x_off, x_sc = (plant.x_max + plant.x_min) / 2, (plant.x_max - plant.x_min) / 2
    u_off, u_sc = (plant.u_max + plant.u_min) / 2, (plant.u_max - plant.u_min) / 2
    if spec.scaling == "box":
        vx_off, vx_sc, vu_off, vu_sc = x_off, x_sc, u_off, u_sc
    else:
        vx_off, vx_sc, vu_off, vu_sc = np.zeros(n), np.ones(n), np.zeros(s), np.ones(s)
    z_off, z_sc = np.concatenate([vx_off, vu_off]), np.concatenate([vx_sc, vu_sc])
    e_c, du_c = error_scale(plant), 2 * u_sc
    Q, R, S = spec.q / e_c**2, spec.r / du_c**2, spec.s_effort / du_c**2

    # one edge (per combination), one rate term, one node's cost and rows, as Functions
    zs, ws, sig, ref = (ca.SX.sym("z", nz), ca.SX.sym("w", s), ca.SX.sym("sigma", nsig),
                        ca.SX.sym("ref", nc))
    z = z_off + z_sc * zs
    x, u_prev = z[:n], z[n:]
    u = u_prev + 2 * vu_sc * ws
    phi = [ca.Function(f"ms_edge{m}", [zs, ws], [(ca.vertcat(
        mod.F(x, u, ca.DM.zeros(mod.nw)), u) - z_off) / z_sc]) for m, mod in enumerate(models)]
    du, eff = (u - u_prev) / du_c, (u - spec.u_ref) / du_c
    res_rate = ca.vertcat(np.sqrt(spec.r) * du, np.sqrt(spec.s_effort) * eff)
    rate = ca.Function("ms_rate", [zs, ws], [ca.sumsqr(res_rate), res_rate])
    xb = zs[:n] if spec.scaling == "box" else (x - x_off) / x_sc
    res_track = np.sqrt(Q) * (ref - x[idx.tolist()])
    res_box = np.sqrt(spec.box_weight) * ca.vertcat(ca.fmax(0, xb - 1), ca.fmax(0, -1 - xb))
    pen = ca.sumsqr(res_box)
    if nsig:  # the exact L1 penalty, a weight per constraint (as the nominal OCP's)
        pen += slack_penalty(spec, split, sig)
    # path rows on the node's state and the input that led to it (z = (x, u_prev))
    rows, lbr, ubr = constraint_rows(plant, rows_c, soft, x, sig, spec, u_prev)
    node = ca.Function("ms_node", [zs, sig, ref],
                       [ca.sumsqr(res_track), res_track, pen,
                        ca.vertcat(res_box, np.sqrt(spec.constraint_weight_sq) * sig), rows])

    lay = _Layout(tree, nz, nsig, s, lbr.size)
    V = ca.SX.sym("V", lay.n_var)
    zi, si, wi = lay.z, lay.sig, lay.w
    P = ca.SX.sym("ref_window", nc, N)
    J, g, res = 0, [], []
    for k in range(N):  # the rate of every non-terminal node, weighted by its stage
        omega = 1.0 / tree.nodes(k)
        for j in range(tree.nodes(k)):
            lr, rr = rate(V[zi(k, j): zi(k, j) + nz], V[wi(k, j): wi(k, j) + s])
            J += omega * lr
            res.append(np.sqrt(omega) * rr)
    for k in range(1, N + 1):  # each node: the gap of its edge, its rows, its cost
        omega = 1.0 / tree.nodes(k)
        for c in range(tree.nodes(k)):
            p = tree.parent(k, c)
            zc, zp = V[zi(k, c): zi(k, c) + nz], V[zi(k - 1, p): zi(k - 1, p) + nz]
            g.append(zc - phi[c % tree.M](zp, V[wi(k - 1, p): wi(k - 1, p) + s]))
            lt, rt, pc, rp, ri = node(zc, V[si(k, c): si(k, c) + nsig], P[:, k - 1])
            g.append(ri)
            J += omega * lt + pc
            res += [np.sqrt(omega) * rt, rp]
    nlp = {"x": V, "p": ca.vec(P), "f": J, "g": ca.vertcat(*g)}
    n_blocks = lay.n_g // (nz + lbr.size)
    lbg = np.tile(np.concatenate([np.zeros(nz), lbr]), n_blocks)
    ubg = np.tile(np.concatenate([np.zeros(nz), ubr]), n_blocks)

    lbx, ubx = np.full(lay.n_var, -np.inf), np.full(lay.n_var, np.inf)
    lim = 1.0 - 2 * spec.bound_margin
    states = [sig_.name for sig_ in plant.states]
    for k in range(1, N + 1):
        for c in range(tree.nodes(k)):
            sl = zi(k, c) + n + np.arange(s)
            if spec.scaling == "box":
                lbx[sl], ubx[sl] = -lim, lim
            else:
                lbx[sl], ubx[sl] = u_off - lim * u_sc, u_off + lim * u_sc
            lbx[si(k, c): si(k, c) + nsig] = 0.0
            for con in simple:
                jx = zi(k, c) + states.index(con.signal)
                i = states.index(con.signal)
                lbx[jx] = max(lbx[jx], (con.lower - vx_off[i]) / vx_sc[i])
                ubx[jx] = min(ubx[jx], (con.upper - vx_off[i]) / vx_sc[i])
    if spec.du_max is not None:
        for k in range(N):
            for j in range(tree.nodes(k)):
                sl = wi(k, j) + np.arange(s)
                lbx[sl], ubx[sl] = -spec.du_max / (2 * vu_sc), spec.du_max / (2 * vu_sc)

    shift_idx, keep, shift_g = lay.warm_start()
    up_idx = np.array([zi(k, 0) + n + np.arange(s) for k in range(N + 1)])
    w_idx = np.array([wi(k, 0) + np.arange(s) for k in range(N)])
    cost_scale = max(1.0, float(np.max(np.concatenate([
        2 * Q * vx_sc[idx] ** 2, 2 * (spec.r + spec.s_effort) * (2 * vu_sc / du_c) ** 2,
        [2 * spec.constraint_weight_sq if nsig else 0.0]]))))
    return Ocp(
        nlp=nlp, nz=nz, nw=s + nsig, N=N, lbx=lbx, ubx=ubx, z0_idx=np.arange(nz),
        u_idx=up_idx[1:], up_idx=up_idx, w_idx=w_idx, shift_idx=shift_idx, shift_keep=keep,
        shift_g_idx=shift_g, lbg=lbg, ubg=ubg, z_scale=z_sc, z_offset=z_off, u_scale=vu_sc,
        u_offset=vu_off, structure={}, Q=Q, R=R, S=S, residual=ca.vertcat(*res),
        cost_scale=cost_scale,
        rates=lay.rates(n), z_nodes=lay.z_nodes(),
        slack_weights=split.weights(spec.constraint_weight),
    )


class _Layout:
    """Where each node's variables and constraint rows sit: node blocks ``[z, sigma (k >= 1),
    w (k < N)]`` and row blocks ``[gap, rows]`` of the nodes k >= 1, stage by stage."""

    def __init__(self, tree: Tree, nz: int, nsig: int, s: int, nr: int) -> None:
        self.tree, self.nz, self.nsig, self.s, self.nr = tree, nz, nsig, s, nr
        self.start: dict[tuple[int, int], int] = {}
        self.g_start: dict[tuple[int, int], int] = {}
        pos = gpos = 0
        for k in range(tree.N + 1):
            for c in range(tree.nodes(k)):
                self.start[k, c] = pos
                pos += nz + (nsig if k else 0) + (s if k < tree.N else 0)
                if k:
                    self.g_start[k, c] = gpos
                    gpos += nz + nr
        self.n_var, self.n_g = pos, gpos

    def z(self, k: int, c: int) -> int:
        return self.start[k, c]

    def sig(self, k: int, c: int) -> int:
        return self.start[k, c] + self.nz

    def w(self, k: int, c: int) -> int:
        return self.start[k, c] + self.nz + (self.nsig if k else 0)

    def warm_start(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``shift_idx``, ``keep`` and ``shift_g`` of :class:`.ocp.Ocp`: node (k, c) <- node
        (k + 1, c) (c < nodes(k) <= nodes(k + 1)); the last stage repeats, its rates start at
        zero (hold the input)."""
        nz, nsig, s, blk = self.nz, self.nsig, self.s, self.nz + self.nr
        shift_idx, keep, shift_g = np.arange(self.n_var), np.ones(self.n_var), np.arange(self.n_g)
        N = self.tree.N
        for k in range(N):
            for c in range(self.tree.nodes(k)):
                shift_idx[self.z(k, c): self.z(k, c) + nz] = self.z(k + 1, c) + np.arange(nz)
                if k:
                    shift_idx[self.sig(k, c): self.sig(k, c) + nsig] = (
                        self.sig(k + 1, c) + np.arange(nsig))
                    shift_g[self.g_start[k, c]: self.g_start[k, c] + blk] = (
                        self.g_start[k + 1, c] + np.arange(blk))
                if k + 1 < N:
                    shift_idx[self.w(k, c): self.w(k, c) + s] = self.w(k + 1, c) + np.arange(s)
                else:
                    keep[self.w(k, c): self.w(k, c) + s] = 0.0
        return shift_idx, keep, shift_g

    def rates(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Ocp.rates``: every node's rate, its first child's u-part and its own."""
        ar, tree = np.arange(self.s), self.tree
        nodes = [(k, j) for k in range(tree.N) for j in range(tree.nodes(k))]
        return (np.concatenate([self.w(k, j) + ar for k, j in nodes]),
                np.concatenate([self.z(k + 1, tree.first_child(k, j)) + n + ar
                                for k, j in nodes]),
                np.concatenate([self.z(k, j) + n + ar for k, j in nodes]))

    def z_nodes(self) -> tuple[np.ndarray, ...]:
        """``Ocp.z_nodes``: per stage, the offsets of its nodes' z blocks."""
        return tuple(np.array([self.z(k, c) for c in range(self.tree.nodes(k))])
                     for k in range(self.tree.N + 1))


def cold_guess(ocp: Ocp, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The scaled decision vector holding state ``x`` and input ``u`` at every node (rates
    and slacks zero)."""
    assert ocp.z_nodes is not None
    v = np.zeros(ocp.n_var)
    z = ocp.scale_z(np.asarray(x, float), np.asarray(u, float))
    for stage in ocp.z_nodes:
        for i in stage:
            v[i: i + ocp.nz] = z
    return v


def stage_inputs(ocp: Ocp, v: np.ndarray, k: int) -> np.ndarray:
    """The inputs u(k) of every scenario, physical units, shape (nodes at stage k + 1, s): the
    u-parts of the nodes at stage k + 1 of the scaled decision vector ``v``. Up to the robust
    horizon, rows of one parent are equal (non-anticipativity); u(0) is one row repeated."""
    assert ocp.z_nodes is not None
    s = ocp.u_idx.shape[1]
    n = ocp.nz - s
    return ocp.u_offset + ocp.u_scale * np.array([v[i + n: i + n + s]
                                                  for i in ocp.z_nodes[k + 1]])
