"""Where every variable sits in the NMPC decision vector, and every row in the constraint vector.

Two layouts, one per OCP builder; both only compute positions (no CasADi, no plant):

- :class:`StageLayout`, the single chain of stages of :mod:`.ocp` (HPIPM's and fatrop's
  layout)::

      V = [z_0, w_0, z_1, w_1, ..., z_{N-1}, w_{N-1}, z_N]
      z_i = (x_i, u_{i-1})                      nz = nx + nu
      w_i = (rate_i, slack_i, terminal_slack_i)  n_stage = nu + n_slack + n_terminal_slack
      g = [gap_0, rows_0, ..., gap_{N-1}, rows_{N-1}, terminal_rows]

- :class:`TreeLayout`, the scenario tree of :mod:`.multistage`: node blocks ``[z, slack
  (k >= 1), rate (k < N)]`` stage by stage, node by node, and row blocks ``[gap, rows]`` of the
  nodes k >= 1 in the same order.

``N`` is the prediction horizon in steps throughout; ``nu`` is the input dimension (the stage
decision's size is ``n_stage``, never ``nw``, which is the model's noise dimension). Every
accessor returns a ``slice`` of the vector; :func:`indices` stacks equal-sized slices into an
index array.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np


def indices(parts: Iterable[slice]) -> np.ndarray:
    """The positions of equal-sized slices as an int array, one row per slice."""
    rows = [np.arange(p.start, p.stop) for p in parts]
    width = rows[0].size if rows else 0
    return np.array(rows, dtype=int).reshape(len(rows), width)


@dataclass(frozen=True)
class StageLayout:
    """The multiple-shooting chain of :mod:`.ocp` (module docstring).

    Attributes:
        horizon: N, the stages (steps) of the prediction, >= 1.
        nx, nu: states and inputs of the model.
        n_slack: slacks of the soft path constraints in each stage decision.
        n_terminal_slack: slacks of the soft terminal constraints in each stage decision
            (free only in the last stage, so that every stage keeps the same size).
        n_rows: constraint rows of each stage (after its gap).
        n_terminal_rows: rows of the terminal constraints, at the end of ``g``.
    """

    horizon: int
    nx: int
    nu: int
    n_slack: int = 0
    n_terminal_slack: int = 0
    n_rows: int = 0
    n_terminal_rows: int = 0

    # sizes --------------------------------------------------------------------------------
    @property
    def nz(self) -> int:
        """Size of the augmented state z = (x, u_prev)."""
        return self.nx + self.nu

    @property
    def n_stage(self) -> int:
        """Size of a stage decision w = (rate, slacks)."""
        return self.nu + self.n_slack + self.n_terminal_slack

    @property
    def stride(self) -> int:
        """Distance between z_i and z_{i+1} in the decision vector."""
        return self.nz + self.n_stage

    @property
    def n_var(self) -> int:
        return self.horizon * self.stride + self.nz

    @property
    def g_stride(self) -> int:
        """Rows of one stage in the constraint vector: its gap and its constraint rows."""
        return self.nz + self.n_rows

    @property
    def n_g(self) -> int:
        return self.horizon * self.g_stride + self.n_terminal_rows

    # the decision vector ------------------------------------------------------------------
    def z(self, i: int) -> slice:
        """z_i, i = 0..N."""
        self._check(i, self.horizon)
        return slice(i * self.stride, i * self.stride + self.nz)

    def x(self, i: int) -> slice:
        """The state part of z_i: x(k+i), i = 0..N."""
        start = self.z(i).start
        return slice(start, start + self.nx)

    def u(self, i: int) -> slice:
        """The input part of z_i: u(k+i-1), i = 0..N (i >= 1: the planned inputs)."""
        start = self.z(i).start + self.nx
        return slice(start, start + self.nu)

    def w(self, i: int) -> slice:
        """The stage decision w_i, i = 0..N-1."""
        self._check(i, self.horizon - 1)
        start = i * self.stride + self.nz
        return slice(start, start + self.n_stage)

    def rate(self, i: int) -> slice:
        """The input rate in w_i (scaled ``u_i - u_{i-1}``), i = 0..N-1."""
        start = self.w(i).start
        return slice(start, start + self.nu)

    def slack(self, i: int) -> slice:
        """The path slacks in w_i, i = 0..N-1."""
        start = self.w(i).start + self.nu
        return slice(start, start + self.n_slack)

    def terminal_slack(self, i: int) -> slice:
        """The terminal slacks in w_i, i = 0..N-1 (free only for i = N - 1)."""
        start = self.w(i).start + self.nu + self.n_slack
        return slice(start, start + self.n_terminal_slack)

    def slacks(self, i: int) -> slice:
        """Every slack of w_i, path then terminal ones."""
        w = self.w(i)
        return slice(w.start + self.nu, w.stop)

    # the constraint vector ----------------------------------------------------------------
    def gap(self, i: int) -> slice:
        """The gap rows ``z_{i+1} - phi(z_i, w_i)``, i = 0..N-1."""
        self._check(i, self.horizon - 1)
        return slice(i * self.g_stride, i * self.g_stride + self.nz)

    def rows(self, i: int) -> slice:
        """The constraint rows of stage i, after its gap, i = 0..N-1."""
        start = self.gap(i).stop
        return slice(start, start + self.n_rows)

    def terminal_rows(self) -> slice:
        start = self.horizon * self.g_stride
        return slice(start, start + self.n_terminal_rows)

    # derived index sets -------------------------------------------------------------------
    def fixed_terminal_slacks(self) -> np.ndarray:
        """Positions of the terminal slacks before the last stage (held at zero)."""
        return indices(self.terminal_slack(i) for i in range(self.horizon - 1)).ravel()

    def shift(self) -> tuple[np.ndarray, np.ndarray]:
        """Warm start by one stage: ``x0 = v[shift_idx] * keep``: z_i <- z_{i+1}, w_i <-
        w_{i+1}; z_N repeats; the last w and the fixed terminal slacks start at zero (hold
        the input)."""
        j = np.arange(self.n_var)
        shift_idx = np.where(j < self.z(self.horizon - 1).stop, j + self.stride, j)
        keep = np.ones(self.n_var)
        keep[self.w(self.horizon - 1)] = 0.0
        keep[self.fixed_terminal_slacks()] = 0.0
        return shift_idx, keep

    def shift_rows(self) -> np.ndarray:
        """The same shift for the constraint multipliers (one block per stage)."""
        jg = np.arange(self.n_g)
        return np.where(jg < (self.horizon - 1) * self.g_stride, jg + self.g_stride, jg)

    def structure(self) -> dict:
        """The stage sizes ``N, nx, nu, ng`` as HPIPM's and fatrop's options name them (their
        ``nx`` is our nz, their ``nu`` our n_stage)."""
        N = self.horizon
        return {"N": N, "nx": [self.nz] * (N + 1), "nu": [self.n_stage] * N + [0],
                "ng": [self.n_rows] * (N - 1) + [self.n_rows + self.n_terminal_rows] + [0]}

    def embedding(self, full: StageLayout) -> tuple[np.ndarray, np.ndarray]:
        """Where this layout's variables and gap rows sit in ``full``'s vectors, for a layout
        without slacks or rows (the screening problem's, :func:`.ocp.build_screen`): z_i and
        the rates keep their places, the slacks and constraint rows are ``full``'s alone."""
        assert self.n_stage == self.nu and (self.horizon, self.nx, self.nu) == (
            full.horizon, full.nx, full.nu)
        parts = []
        for i in range(self.horizon + 1):
            parts.append(full.z(i))
            if i < self.horizon:
                parts.append(full.rate(i))
        var_idx = np.concatenate([np.arange(p.start, p.stop) for p in parts])
        gap_idx = indices(full.gap(i) for i in range(self.horizon)).ravel()
        return var_idx, gap_idx

    # packing ------------------------------------------------------------------------------
    def pack(self, z: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The decision vector from z_0..z_N ``(N + 1, nz)`` and w_0..w_{N-1} ``(N,
        n_stage)``."""
        N = self.horizon
        z, w = np.asarray(z, float), np.asarray(w, float)
        if z.shape != (N + 1, self.nz) or w.shape != (N, self.n_stage):
            raise ValueError(f"pack: z {z.shape}, w {w.shape}; want ({N + 1}, {self.nz}), "
                             f"({N}, {self.n_stage})")
        return np.concatenate([np.hstack([z[:N], w]).ravel(), z[N]])

    def unpack(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(z, w)`` of :meth:`pack` from a decision vector (copies)."""
        N, v = self.horizon, np.asarray(v)
        if v.shape != (self.n_var,):
            raise ValueError(f"unpack: v {v.shape}; want ({self.n_var},)")
        blocks = v[:N * self.stride].reshape(N, self.stride)
        z = np.vstack([blocks[:, :self.nz], v[N * self.stride:][None, :]])
        return z.copy(), blocks[:, self.nz:].copy()

    def hold(self, z: np.ndarray) -> np.ndarray:
        """The decision vector holding ``z`` at every stage, every w zero (the cold guess)."""
        N = self.horizon
        return self.pack(np.tile(np.asarray(z, float), (N + 1, 1)), np.zeros((N, self.n_stage)))

    @staticmethod
    def _check(i: int, last: int) -> None:
        if not 0 <= i <= last:
            raise IndexError(f"stage {i} outside 0..{last}")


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


@dataclass(frozen=True)
class TreeLayout:
    """The scenario tree's vectors (module docstring): node ``(k, c)`` holds ``z`` (nz), for
    k >= 1 its ``n_slack`` slacks, for k < N its rate (nu); its row block (k >= 1) is its gap
    (nz) and its ``n_rows`` constraint rows."""

    tree: Tree
    nx: int
    nu: int
    n_slack: int = 0
    n_rows: int = 0
    _start: dict[tuple[int, int], int] = field(init=False, repr=False, compare=False)
    _g_start: dict[tuple[int, int], int] = field(init=False, repr=False, compare=False)
    n_var: int = field(init=False)
    n_g: int = field(init=False)

    def __post_init__(self) -> None:
        start, g_start, pos, gpos = {}, {}, 0, 0
        for k, c in self.nodes():
            start[k, c] = pos
            pos += self.nz + (self.n_slack if k else 0) + (self.nu if k < self.horizon else 0)
            if k:
                g_start[k, c] = gpos
                gpos += self.nz + self.n_rows
        for name, value in (("_start", start), ("_g_start", g_start), ("n_var", pos),
                            ("n_g", gpos)):
            object.__setattr__(self, name, value)

    @property
    def horizon(self) -> int:
        return self.tree.N

    @property
    def nz(self) -> int:
        return self.nx + self.nu

    @property
    def n_stage(self) -> int:
        """A node's decisions beside z: its rate and its slacks."""
        return self.nu + self.n_slack

    def nodes(self, stages: Iterable[int] | None = None) -> list[tuple[int, int]]:
        """The nodes ``(k, c)`` of ``stages`` (default 0..N), in the vectors' order."""
        ks = range(self.horizon + 1) if stages is None else stages
        return [(k, c) for k in ks for c in range(self.tree.nodes(k))]

    def z(self, k: int, c: int) -> slice:
        start = self._start[k, c]
        return slice(start, start + self.nz)

    def x(self, k: int, c: int) -> slice:
        start = self._start[k, c]
        return slice(start, start + self.nx)

    def u(self, k: int, c: int) -> slice:
        """The input part of node (k, c)'s z: the input that led to it."""
        start = self._start[k, c] + self.nx
        return slice(start, start + self.nu)

    def slack(self, k: int, c: int) -> slice:
        """The slacks of node (k, c), k >= 1 (empty at the root)."""
        start = self._start[k, c] + self.nz
        return slice(start, start + (self.n_slack if k else 0))

    def rate(self, k: int, c: int) -> slice:
        """The rate of node (k, c), k < N."""
        if k >= self.horizon:
            raise IndexError(f"stage {k}: the last stage has no rate")
        start = self.slack(k, c).stop
        return slice(start, start + self.nu)

    def gap(self, k: int, c: int) -> slice:
        """The gap rows of the edge into node (k, c), k >= 1."""
        start = self._g_start[k, c]
        return slice(start, start + self.nz)

    def rows(self, k: int, c: int) -> slice:
        start = self.gap(k, c).stop
        return slice(start, start + self.n_rows)

    def row_block(self, k: int, c: int) -> slice:
        """Node (k, c)'s gap and rows."""
        return slice(self.gap(k, c).start, self.rows(k, c).stop)

    def nominal_inputs(self) -> np.ndarray:
        """``(N + 1, nu)`` positions of the u-parts of the nominal path's nodes (k, 0)."""
        return indices(self.u(k, 0) for k in range(self.horizon + 1))

    def nominal_rates(self) -> np.ndarray:
        """``(N, nu)`` positions of the nominal path's rates."""
        return indices(self.rate(k, 0) for k in range(self.horizon))

    def shift(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``shift_idx``, ``keep`` and ``shift_g`` of :class:`.ocp.Ocp`: node (k, c) <- node
        (k + 1, c) (c < nodes(k) <= nodes(k + 1)); the last stage repeats, its rates start at
        zero (hold the input)."""
        shift_idx, keep, shift_g = np.arange(self.n_var), np.ones(self.n_var), np.arange(self.n_g)
        for k, c in self.nodes(range(self.horizon)):
            _move(shift_idx, self.z(k, c), self.z(k + 1, c))
            if k:
                _move(shift_idx, self.slack(k, c), self.slack(k + 1, c))
                _move(shift_g, self.row_block(k, c), self.row_block(k + 1, c))
            if k + 1 < self.horizon:
                _move(shift_idx, self.rate(k, c), self.rate(k + 1, c))
            else:
                keep[self.rate(k, c)] = 0.0
        return shift_idx, keep, shift_g

    def rates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``Ocp.rates``: every node's rate, its first child's u-part and its own."""
        nodes = self.nodes(range(self.horizon))
        first = self.tree.first_child
        return (indices(self.rate(k, j) for k, j in nodes).ravel(),
                indices(self.u(k + 1, first(k, j)) for k, j in nodes).ravel(),
                indices(self.u(k, j) for k, j in nodes).ravel())

    def z_nodes(self) -> tuple[np.ndarray, ...]:
        """``Ocp.z_nodes``: per stage, the offsets of its nodes' z blocks."""
        return tuple(np.array([self.z(k, c).start for c in range(self.tree.nodes(k))])
                     for k in range(self.horizon + 1))


def _move(target: np.ndarray, to: slice, source: slice) -> None:
    """``target[to] = positions of source`` (a block of the shift)."""
    target[to] = np.arange(source.start, source.stop)
