"""The batched rollout-and-cost engine shared by sampling controllers and particle methods.

One :class:`Rollout` is built per (model, horizon Tp, batch size B, options). It evaluates, in
ONE CasADi call, for every sample j = 1..B of a batch: the predicted trajectory from an initial
state x0_j under a control sequence U_j (optionally with process-noise samples W_j), the
expected measurements, the applied inputs and the per-sample cost terms. Inside, a one-sample
Function (the horizon unrolled in SX) is mapped over the batch (``Function.map``, serial: on
two cores ``thread`` maps were slower), so the generated code is a loop, not B copies.

Prediction, for i = 0..Tp-1 (``u_prev`` = the decision applied before the horizon,
``ua_prev`` = the input actually applied before it)::

    ua(i) = clip(u_st(x(i), ua(i-1)) + U(i))      if a stabilizer is given, else clip(U(i))
    x(i+1) = F(x(i), ua(i), W(i))                  (W = 0 without noise samples)

where clipping to the plant's input bounds is on by default (the simulator clips the applied
input too, so predictions match what the plant will receive).

Cost terms per sample (weights are diagonal, given as vectors, default 1 or 0 as stated):

    innovation = sum_m q_meas (y - h(x(0)))^2                 (paper eq. 14 numerator)
    prior      = sum_n q_prior (x(0) - x_prior)^2             (arrival cost; q_prior = 0)
    tracking   = sum_{i=1..Tp} sum_c q_track (r(i) - x_c(i))^2  (eq. 15 / eq. 5 first sum)
    effort     = sum_{i=0..Tp-1} sum_s r_effort (u(i) - u_ref)^2      (eq. 16; u_ref = 0)
    rate       = sum_{i=0..Tp-1} sum_s r_rate (u(i) - u(i-1))^2, u(-1) = u_prev (eq. 17 / eq. 5)
    constraint = sum_{i=1..Tp} sum_c q_con v_c(x(i))          (the plant's constraints; q_con = 0)
    J          = innovation + prior + tracking + effort + rate + constraint

``x_c`` are the tracked states (default: the plant's controlled states) and ``r(i)`` the
reference at the i-th predicted instant. With an ``objective``
(:class:`nmpcbench.core.objective.Objective`) the tracking term is that cost instead,
``sum_{i=0..Tp-1} l(x(i+1), u(i), u(i) - u(i-1), r(i+1), p) + m(x(Tp), r(Tp), p)`` (``q_track``
unused), in the same slot of ``terms`` so that every consumer keeps its layout.
``v_c = max(0, lower_c - z_c, z_c - upper_c)`` is the violation of the plant's constraint c
(:mod:`nmpcbench.core.constraints`, on a state, the noise-free output or an expression of the
predicted state and the applied input that led to it; a terminal one on x(Tp) only) by the
predicted state, in the constraint's unit: a linear (exact-penalty) term, zero inside the
bounds; its weights default to 0, so a controller opts in (the shipped ones use ``weight_c /
scale_c``). Plants without constraints have no ``q_con`` input. ``u`` in
effort and rate is the decision sequence U (``penalize="decision"``, default) or the applied
one (``"applied"``); they coincide without stabilizer and clipping.

Layout: numpy arrays batch first, C-order (the codegen module says why)::

    inputs   x0 (B, n) or (n,) with shared_x0   U (B, Tp, s)   W (B, Tp, nw) with noise
             u_prev, ua_prev (s,)   y (m,)   r (Tp, nc)   x_prior (n,)
             q_meas (m,)  q_prior (n,)  q_track (nc,)  r_effort (s,)  u_ref (s,)  r_rate (s,)
             q_con (n_con,) with constraints
    outputs  X (B, Tp, n) = x(1..Tp)   Y (B, Tp, m) = h(x(1..Tp))   Y0 (B, m) = h(x(0))
             UA (B, Tp, s) applied inputs   terms (B, 6) in the order of TERMS   J (B,)

Two ways to call it:

- ``rollout(x0=..., U=..., ...)``: an ordinary call on numpy arrays, returns a dict of the
  outputs (allocates; ~80 us of call overhead; fine outside inner loops).
- ``b = rollout.bind()``: a :class:`RolloutBuffers` with preallocated arrays named as above;
  write inputs in place (``b.U[...] = ...``), call ``b()``, read ``b.terms``. Weights default to
  the values above; set them once after ``bind``. With the compiled path this costs ~5 us for a
  20-sample, 10-step CSTR rollout.

Use by the sampling methods:

- MPPI: ``Rollout(model, Tp, K, shared_x0=True)``; each step write x_hat into ``b.x0``, the K
  perturbed sequences into ``b.U``, ``u_prev``, the reference window into ``b.r``; set
  ``q_track`` = diag(Q), ``r_rate`` = diag(R), ``r_effort`` = 0 once; weights
  ``exp(-(b.J - b.J.min()) / lambda)``.
- PF-MPC: the control particle filter is the same call (particles over control sequences);
  the state particle filter is ``Rollout(model, 1, Np, noise=True)`` with ``U`` filled with the
  applied input: ``b.X[:, 0]`` are the propagated particles and ``b.Y[:, 0]`` their expected
  measurements (or ``innovation`` with ``q_meas = 1 / sigma_v^2`` for Gaussian log-weights).
- CACC: ``Rollout(model, Tp, N)`` (N ants) with per-ant x0; the first five terms, normalized
  per term by the worst ant, are its eqs. 13-17 (the constraint term, normalized the same way,
  is ours).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.core.constraints import signal_expression
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import DiscreteModel
from nmpcbench.core.objective import Objective

TERMS = ("innovation", "prior", "tracking", "effort", "rate", "constraint")
INPUTS = ("x0", "U", "W", "u_prev", "ua_prev", "y", "r", "x_prior",
          "q_meas", "q_prior", "q_track", "r_effort", "u_ref", "r_rate", "q_con")
OUTPUTS = ("X", "Y", "Y0", "UA", "terms", "J")
WEIGHT_DEFAULTS = {"q_meas": 1.0, "q_prior": 0.0, "q_track": 1.0, "r_effort": 1.0,
                    "u_ref": 0.0, "r_rate": 1.0, "q_con": 0.0}


class Rollout:
    """Batched rollout-and-cost Function (see the module docstring for the maths and layout).

    Args:
        model: the shared discrete model.
        horizon: number of predicted steps Tp (>= 1).
        batch: number of samples B per call (>= 1).
        tracked: indices of the states in the tracking term (default: the plant's controlled
            states).
        shared_x0: one initial state for the whole batch (MPPI, control-only CACC).
        noise: take process-noise samples W (otherwise the prediction is noise-free).
        stabilizer: optional CasADi Function ``(x, u_prev) -> u_st`` added to every predicted
            decision (``u = u_st + U``).
        clip_inputs: clip the applied inputs to the plant's bounds inside the prediction.
        penalize: ``"decision"`` or ``"applied"`` inputs in the effort and rate terms.
        path: evaluation path of :meth:`bind` (``"auto"``, ``"compiled"``, ``"interpreted"``).
        objective: a custom cost in the tracking term's place (module docstring).
    """

    def __init__(
        self,
        model: DiscreteModel,
        horizon: int,
        batch: int,
        *,
        tracked: Sequence[int] | None = None,
        shared_x0: bool = False,
        noise: bool = False,
        stabilizer: ca.Function | None = None,
        clip_inputs: bool = True,
        penalize: str = "decision",
        path: str = "auto",
        objective: Objective | None = None,
    ) -> None:
        _check_options(model, horizon, batch, tracked, stabilizer, penalize)
        self.model, self.Tp, self.batch = model, int(horizon), int(batch)
        self.tracked = tuple(model.plant.reference.indices if tracked is None else tracked)
        self.shared_x0, self.noise, self.path_requested = bool(shared_x0), bool(noise), path
        self.constraints = model.plant.constraints
        self.objective = objective
        self.sizes = self._sizes()
        self.input_names = tuple(k for k in INPUTS if (k != "W" or self.noise)
                                 and (k != "q_con" or self.constraints))
        #: the inputs with one value per sample (the others are shared by the batch)
        self.per_sample = frozenset({"U", "W"} | (set() if self.shared_x0 else {"x0"}))
        #: the one-sample Function (inputs ``input_names``, outputs OUTPUTS) and its map over
        #: the batch; both public so that fused loops (CACC) can call them inside their graphs
        self.one_sample: ca.Function = self._one_sample(stabilizer, clip_inputs, penalize)
        shared = [i for i, k in enumerate(self.input_names) if k not in self.per_sample]
        self.function: ca.Function = self.one_sample.map(
            f"rollout_{self.batch}x{self.Tp}", "serial", self.batch, shared, [])

    def _sizes(self) -> dict[str, tuple[int, ...]]:
        """The numpy shape of every input and output (module docstring, batch first)."""
        md, B, Tp, nc = self.model, self.batch, self.Tp, len(self.tracked)
        return {
            "x0": (md.n,) if self.shared_x0 else (B, md.n),
            "U": (B, Tp, md.nu), "W": (B, Tp, md.nw),
            "u_prev": (md.nu,), "ua_prev": (md.nu,), "y": (md.ny,),
            "r": (Tp, nc), "x_prior": (md.n,), "q_meas": (md.ny,),
            "q_prior": (md.n,), "q_track": (nc,), "r_effort": (md.nu,),
            "u_ref": (md.nu,), "r_rate": (md.nu,), "q_con": (len(self.constraints),),
            "X": (B, Tp, md.n), "Y": (B, Tp, md.ny),
            "Y0": (B, md.ny), "UA": (B, Tp, md.nu),
            "terms": (B, len(TERMS)), "J": (B,),
        }

    def _one_sample(self, stabilizer, clip_inputs: bool, penalize: str) -> ca.Function:
        """The rollout of one sample with the horizon unrolled (SX)."""
        md, Tp = self.model, self.Tp
        s, m, nw, nc = md.nu, md.ny, md.nw, len(self.tracked)
        sym = {k: ca.SX.sym(k, int(np.prod(self.sizes[k][-2:] if k in ("U", "W", "r") else
                                           self.sizes[k][-1:]))) for k in self.input_names}
        u_lo, u_hi = ca.DM(md.plant.u_min), ca.DM(md.plant.u_max)
        x, ua_last, u_last = sym["x0"], sym["ua_prev"], sym["u_prev"]
        X, Y, UA = [], [], []
        tracking: Any = 0
        effort: Any = 0
        rate: Any = 0
        constraint: Any = 0
        violation = self._violation(sym.get("q_con"))
        for i in range(Tp):
            u = sym["U"][i * s:(i + 1) * s]
            ua = u if stabilizer is None else stabilizer(x, ua_last) + u
            if clip_inputs:
                ua = ca.fmin(ca.fmax(ua, u_lo), u_hi)
            w = sym["W"][i * nw:(i + 1) * nw] if self.noise else ca.DM.zeros(nw)
            x = md.F(x, ua, w)
            up = u if penalize == "decision" else ua
            effort += ca.dot(sym["r_effort"], (up - sym["u_ref"]) ** 2)
            rate += ca.dot(sym["r_rate"], (up - u_last) ** 2)
            r_i = sym["r"][i * nc:(i + 1) * nc]
            for part in self._tracking_parts(sym["q_track"], x, up, up - u_last, r_i,
                                             i == Tp - 1):
                tracking += part
            if violation is not None:
                constraint += violation(x, ua, i == Tp - 1)
            X.append(x)
            Y.append(md.H(x, ca.DM.zeros(m)))
            UA.append(ua)
            ua_last, u_last = ua, up
        y0, innovation, prior = estimation_terms(md)(sym["x0"], sym["y"], sym["x_prior"],
                                                     sym["q_meas"], sym["q_prior"])
        terms = ca.vertcat(innovation, prior, tracking, effort, rate, constraint)
        outs = [ca.vertcat(*X), ca.vertcat(*Y), y0, ca.vertcat(*UA), terms, ca.sum1(terms)]
        return ca.Function("rollout1", [sym[k] for k in self.input_names], outs,
                           list(self.input_names), list(OUTPUTS))

    def _tracking_parts(self, q_track: ca.SX, x: ca.SX, u: ca.SX, du: ca.SX, r: ca.SX,
                        last: bool) -> list[Any]:
        """What stage i adds to the tracking term, each part added in turn: the weighted
        squared error of the tracked states, or the objective's stage cost (and at the last
        stage its terminal cost) in that term's place."""
        if self.objective is None:
            return [ca.dot(q_track, (r - x[list(self.tracked)]) ** 2)]
        plant = self.model.plant
        parts = [self.objective.stage_cost(plant, x, u, du, r, self.tracked)]
        if last:
            parts.append(self.objective.terminal_cost(plant, x, r, self.tracked))
        return parts

    def _violation(self, q_con: ca.SX | None) -> Callable[[ca.SX, ca.SX, bool], Any] | None:
        """``(x, u, last) -> sum_c q_con_c v_c(x, u)`` over the plant's constraints (finite
        sides only; terminal ones where ``last``), or None without constraints."""
        if q_con is None:
            return None
        plant = self.model.plant

        def weighted(x: ca.SX, u: ca.SX, last: bool) -> Any:
            z = signal_expression(plant, x, u=u)
            total: Any = 0
            for j, c in enumerate(self.constraints):
                if c.terminal and not last:
                    continue
                sides = [s for s in (c.lower - z[j] if math.isfinite(c.lower) else None,
                                     z[j] - c.upper if math.isfinite(c.upper) else None)
                         if s is not None]
                v = ca.fmax(sides[0], sides[1]) if len(sides) == 2 else sides[0]
                total += q_con[j] * ca.fmax(v, 0)
            return total

        return weighted

    # ordinary call ---------------------------------------------------------------------------
    def __call__(self, **inputs: np.ndarray) -> dict[str, np.ndarray]:
        """Evaluate on numpy arrays (shapes as in the module docstring; weights optional).

        Missing ``u_prev``/``ua_prev``/``y``/``r``/``x_prior``/``W`` are zero.
        """
        unknown = sorted(set(inputs) - set(self.input_names))
        if unknown:
            raise ConfigError(f"Rollout: unknown inputs {unknown}; valid: {self.input_names}")
        args = []
        for k in self.input_names:
            if k in ("x0", "U") and k not in inputs:
                raise ConfigError(f"Rollout: input {k!r} is required, shape {self.sizes[k]}")
            default = WEIGHT_DEFAULTS.get(k, 0.0)
            val = np.broadcast_to(np.asarray(inputs.get(k, default), float), self.sizes[k])
            args.append(_to_casadi(val, k in self.per_sample))
        res = self.function(*args)
        return {k: np.asarray(v).T.reshape(self.sizes[k]) for k, v in zip(OUTPUTS, res,
                                                                           strict=True)}

    # fast path ---------------------------------------------------------------------------------
    def bind(self, path: str | None = None) -> RolloutBuffers:
        """Preallocated buffers and the (compiled or interpreted) Function bound to them."""
        return _bind(self, self.path_requested if path is None else path)


def _check_options(model: DiscreteModel, horizon: int, batch: int,
                   tracked: Sequence[int] | None, stabilizer: ca.Function | None,
                   penalize: str) -> None:
    """Refuse, with one line, what :class:`Rollout` cannot build."""
    for name, value in (("horizon", horizon), ("batch", batch)):
        if int(value) != value or value < 1:
            raise ConfigError(f"Rollout: {name} = {value} must be an integer >= 1")
    if penalize not in ("decision", "applied"):
        raise ConfigError(f"Rollout: penalize = {penalize!r}; use 'decision' or 'applied'")
    indices = tuple(model.plant.reference.indices if tracked is None else tracked)
    if any(i < 0 or i >= model.n for i in indices):
        raise ConfigError(f"Rollout: tracked {indices} must index states 0..{model.n-1}")
    _check_stabilizer(model, stabilizer)


def _check_stabilizer(model: DiscreteModel, stabilizer: ca.Function | None) -> None:
    """The stabilizer, if any, maps (x[n], u_prev[s]) to u_st[s]."""
    if stabilizer is not None and (stabilizer.size1_in(0) != model.n
                                   or stabilizer.size1_out(0) != model.nu):
        raise ConfigError(f"Rollout: the stabilizer must map (x[{model.n}], u_prev"
                          f"[{model.nu}]) to u_st[{model.nu}]")


def estimation_terms(model: DiscreteModel) -> ca.Function:
    """The estimation part of the cost terms of one sample, as a Function (SX).

    ``(x0[n], y[m], x_prior[n], q_meas[m], q_prior[n]) -> (y0 = h(x0), innovation, prior)``
    with ``innovation = sum q_meas (y - h(x0))^2`` (paper eq. 14 numerator) and
    ``prior = sum q_prior (x0 - x_prior)^2`` (arrival cost), exactly as in the rollout's terms.
    Map it (``.map(N)``) to score a batch of states without predicting (CACC's state block).
    """
    n, m = model.n, model.ny
    x0, y, x_prior = ca.SX.sym("x0", n), ca.SX.sym("y", m), ca.SX.sym("x_prior", n)
    q_meas, q_prior = ca.SX.sym("q_meas", m), ca.SX.sym("q_prior", n)
    y0 = model.H(x0, ca.DM.zeros(m))
    innovation = ca.dot(q_meas, (y - y0) ** 2)
    prior = ca.dot(q_prior, (x0 - x_prior) ** 2)
    return ca.Function("estimation_terms", [x0, y, x_prior, q_meas, q_prior],
                       [y0, innovation, prior], ["x0", "y", "x_prior", "q_meas", "q_prior"],
                       ["y0", "innovation", "prior"])


def _to_casadi(val: np.ndarray, per_sample: bool) -> np.ndarray:
    """A batch-first numpy array as the CasADi (rows, cols) matrix it stands for."""
    val = np.ascontiguousarray(val)
    return val.reshape(val.shape[0], -1).T if per_sample else val.reshape(-1, 1)


@dataclass(frozen=True, eq=False)
class RolloutBuffers:
    """A bound :class:`Rollout`: named numpy views on preallocated buffers, ``b()`` evaluates.

    The fields are the inputs and outputs of the module docstring, with their shapes (``W`` is
    None without noise samples, ``q_con`` without constraints); write inputs in place
    (``b.U[...] = U`` or ``np.copyto(b.U, U)``), never rebind them. ``path`` says which
    evaluation path is used (``"compiled"`` or ``"interpreted"``) and ``path_reason`` why, when
    interpreted.
    """

    rollout: Rollout
    path: str
    path_reason: str
    x0: np.ndarray
    U: np.ndarray
    W: np.ndarray | None
    u_prev: np.ndarray
    ua_prev: np.ndarray
    y: np.ndarray
    r: np.ndarray
    x_prior: np.ndarray
    q_meas: np.ndarray
    q_prior: np.ndarray
    q_track: np.ndarray
    r_effort: np.ndarray
    u_ref: np.ndarray
    r_rate: np.ndarray
    q_con: np.ndarray | None
    X: np.ndarray
    Y: np.ndarray
    Y0: np.ndarray
    UA: np.ndarray
    terms: np.ndarray
    J: np.ndarray
    _buffered: Buffered = field(repr=False)  # owns the Function and the memory of the views

    def __call__(self) -> None:
        self._buffered._eval()


def _bind(rollout: Rollout, path: str) -> RolloutBuffers:
    """Compile (or not) ``rollout.function``, bind it to buffers and name their views."""
    b = Buffered(rollout.function, path)
    views: dict[str, np.ndarray | None] = {"W": None, "q_con": None}
    for arr, name in zip(b.inputs, rollout.input_names, strict=True):
        view = arr.reshape(rollout.sizes[name])
        view[...] = WEIGHT_DEFAULTS.get(name, 0.0)
        views[name] = view
    for arr, name in zip(b.outputs, OUTPUTS, strict=True):
        views[name] = arr.reshape(rollout.sizes[name])
    return RolloutBuffers(rollout=rollout, path=b.path, path_reason=b.reason, _buffered=b,
                          **views)  # type: ignore[arg-type]
