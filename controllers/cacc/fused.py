"""The fused inner loop of CACC: all l_max iterations of one time step in ONE compiled call.

``inner_loop="fused"`` replaces the Python loop of ``NumpyLoop._search`` (about 35 numpy calls per
iteration around the batched rollout) by one CasADi Function per (model, settings), evaluated
through :func:`nmpcbench.controllers.cacc.compiling.compiled` (gcc-compiled and cached, or
interpreted). It consumes the step's random numbers -- the normals Z (eq. 18 sampling), the
uniforms of ``bounds="resample"``, the prediction-noise samples, then the propagation's --
drawn by :meth:`FusedLoop.draw` and :meth:`FusedLoop.propagate` into its input buffers in the
order the numpy path draws them, so both paths follow the same random stream and differ by
rounding only.

Structure of the Function (MX; the colony is (D, N), one ant per column):

- the propagation from the previous step (:mod:`nmpcbench.controllers.cacc.propagation`,
  mirrored by :func:`nmpcbench.controllers.cacc.fused_graph.propagate_controls`, the batched
  F and the box) when the input ``propagate`` is 1, the given colony as it is when 0 (k = 0);
  a short-circuit branch, so the colony is copied exactly;
- one Function per iteration kind and block, generated once and *called* l_max times (the
  iterations are unrolled as calls, so the C code does not grow with l_max):
  ``first`` (evaluate the propagated colony, rank, eq. 18 width) and ``later`` (sample the
  pheromone around the best point, keep the ants in the box, then the same);
- evaluating = the rollout engine's mapped Function (:class:`nmpcbench.compute.rollout.Rollout`),
  or, for the state block of ``coupling="sequential"``,
  :func:`nmpcbench.compute.rollout.estimation_terms` mapped over the ants -- the cost code is not
  duplicated;
- ranking, width and output mirror :mod:`nmpcbench.controllers.cacc.colony` (see
  :mod:`nmpcbench.controllers.cacc.fused_graph`).

With ``carry_best`` the carried point is ant 0 of the propagated colony; the numpy path makes it
the incumbent before ranking the first iteration, which selects the same ant as the argmin of
that iteration (it takes part in the normalization either way, and ties go to the lower index),
so the fused Function needs no flag for it. (One degenerate difference: should the carried
ant's prediction blow up, the numpy path lets its non-finite raw terms into the worst-ant
maxima -- every J becomes NaN or that term drops out -- while the fused path treats it like any
blown-up ant, J = inf.)

Inputs (numpy views on the buffers, batch first; :class:`FusedBuffers`): ``chi`` (N, D) the
previous step's final colony (its ant 0 the carried point, with ``carry_best``) or the initial
colony, ``Z`` (l_max, N, D), ``u01`` (l_max, N, D) with resample, ``W`` (l_max, N, T_p, nw)
with prediction noise, the rollout's shared inputs (``u_prev``, ``ua_prev``, ``y``, ``r``,
``x_prior``, the weights ``q_*``, ``r_*``, ``u_ref``, ``q_con`` with constraints; ``x0`` in
control-only mode), ``weights`` of eq. 13 (the rollout's TERMS: eqs. 14-17 and the arrival
cost, and the constraint term where it is active) and the propagation's: ``propagate`` (1,),
``V`` (N, T_c, s) the walk's scaled steps, in joint mode ``w_prop`` (N, nw) the process noise
and ``x_hat`` (n,) the previous estimate (``x_prior`` is then F(x_hat, ua_prev, 0)), with
resample ``u01_prop`` (N, D). Outputs: ``chi_out`` (N, D) the final
colony, ``best`` (D,) the best point of the step, ``chi_hat`` (D,) the eq. 19 output (or the
best point) and ``J_min`` (1,) the minimum J of the last iteration.

:class:`FusedLoop` follows :class:`nmpcbench.controllers.cacc.loops.InnerLoop`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from nmpcbench.compute.rollout import OUTPUTS, WEIGHT_DEFAULTS, estimation_terms
from nmpcbench.controllers.cacc import fused_graph as fg
from nmpcbench.controllers.cacc.compiling import compiled
from nmpcbench.controllers.cacc.loops import LoopResult, LoopSpec
from nmpcbench.controllers.cacc.propagation import draw_noise, draw_propagation, sigma_v

Evaluate = Callable[[ca.MX, ca.MX | None, dict[str, ca.MX]], ca.MX]
_TERMS_OUT = OUTPUTS.index("terms")
_EST_PARAMS = ("y", "x_prior", "q_meas", "q_prior")


@dataclass(frozen=True, eq=False)
class FusedBuffers:
    """Named numpy views on the fused Function's buffers (shapes in the module docstring).

    Write inputs in place (``b.Z[...] = ...``), never rebind them: the Function holds their
    addresses. ``u01``, ``W``, ``x0``, ``q_con``, ``w_prop``, ``x_hat`` and ``u01_prop`` are
    None where the configuration or the plant has no such input.
    """

    chi: np.ndarray
    Z: np.ndarray
    u01: np.ndarray | None
    W: np.ndarray | None
    x0: np.ndarray | None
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
    weights: np.ndarray
    propagate: np.ndarray
    V: np.ndarray
    w_prop: np.ndarray | None
    x_hat: np.ndarray | None
    u01_prop: np.ndarray | None
    chi_out: np.ndarray
    best: np.ndarray
    chi_hat: np.ndarray
    J_min: np.ndarray


class FusedLoop:
    """The fused inner loop of one CACC configuration, bound to numpy buffers, built from a
    :class:`~nmpcbench.controllers.cacc.loops.LoopSpec` (its ``path`` is the evaluation path
    for :func:`compiled`)."""

    def __init__(self, spec: LoopSpec) -> None:
        rollout, box, st, nx, sequential = (spec.rollout, spec.box, spec.st, spec.nx,
                                            spec.sequential)
        floor, weights, q_prior, path = spec.floor, spec.weights, spec.q_prior, spec.path
        q_con = spec.q_con
        self.rollout, self.box, self.st, self.nx = rollout, box, st, nx
        self.sequential = sequential
        self.n_terms = weights.size
        self.floor = floor if np.any(floor > 0) else None
        self.n_ants, self.L, self.D = st.N, st.l_max, nx + st.T_c * rollout.model.nu
        self.resample, self.noise = st.bounds == "resample", rollout.noise
        self.shared = [k for k in rollout.input_names if k not in rollout.per_sample]
        fn, in_shapes, out_shapes = self._build()
        self.function = fn
        self._b = compiled(fn, path)
        self.path, self.path_reason = self._b.path, self._b.reason
        views: dict[str, np.ndarray | None] = dict.fromkeys(
            ("u01", "W", "x0", "q_con", "w_prop", "x_hat", "u01_prop"))
        for arr, name in zip(self._b.inputs, fn.name_in(), strict=True):
            arr[...] = WEIGHT_DEFAULTS.get(name, 0.0)  # the rollout's default weights
            views[name] = arr.reshape(in_shapes[name])
        for arr, name in zip(self._b.outputs, fn.name_out(), strict=True):
            views[name] = arr.reshape(out_shapes[name])
        self.buffers = b = FusedBuffers(**views)  # type: ignore[arg-type]
        b.weights[...] = weights
        b.q_prior[...] = q_prior
        if b.q_con is not None and q_con is not None:
            b.q_con[...] = q_con
        self.chi, self.x_prior = b.chi, b.x_prior
        self._noise_model = rollout.model.plant.process_noise
        self._sigma_v = sigma_v(st, rollout.model.nu)
        self._eval = self._b._eval

    def __call__(self) -> None:
        self._eval()

    # the InnerLoop protocol ------------------------------------------------------------------
    def draw(self, rng: np.random.Generator) -> None:
        """The step's random numbers, straight into the input buffers."""
        b = self.buffers
        rng.standard_normal(out=b.Z)
        if b.u01 is not None:
            rng.random(out=b.u01)
        if b.W is not None:
            draw_noise(self._noise_model, rng, b.W)

    def propagate(self, rng: np.random.Generator, u_dec: np.ndarray, u_applied: np.ndarray,
                  x_hat: np.ndarray, carried: np.ndarray | None) -> None:
        """The propagation's random numbers into the buffers; the next :meth:`search`
        propagates (``u_dec``/``u_applied`` reach it as its ``u_prev``/``ua_prev``)."""
        b = self.buffers
        draw_propagation(rng, self._sigma_v, b.V, self._noise_model, b.w_prop, b.u01_prop)
        if carried is not None:
            b.chi[0] = carried
        if b.x_hat is not None:
            b.x_hat[...] = x_hat
        b.propagate[0] = 1.0

    def search(self, y: np.ndarray, u_prev: np.ndarray, ua_prev: np.ndarray, r: np.ndarray,
               carried: bool) -> LoopResult:
        """One call of the fused Function (``carried`` needs no flag: module docstring)."""
        b = self.buffers
        if self.nx:  # the measurement (control-only mode passes the state, written to x0)
            b.y[...] = y
        b.u_prev[...] = u_prev
        b.ua_prev[...] = ua_prev
        b.r[...] = r
        if b.x0 is not None:  # control-only: every ant predicts from the given state
            b.x0[...] = y
        self._eval()
        b.propagate[0] = 0.0  # until the next propagate
        np.copyto(b.chi, b.chi_out)
        return LoopResult(b.chi_hat.copy(), b.best.copy(), float(b.J_min[0]))

    # graph -------------------------------------------------------------------------------------
    def _build(self) -> tuple[ca.Function, dict, dict]:
        """The Function of one time step and the numpy shapes of its inputs and outputs."""
        ro, n_ants, L, D = self.rollout, self.n_ants, self.L, self.D
        top = [k for k in self.shared if not (self.sequential and k == "x0")]
        sym = self._symbols(top)
        outs = self._step_outputs(sym, {k: sym[k] for k in top})
        names_in = list(sym)
        fn = ca.Function(f"cacc_fused_{n_ants}x{ro.Tp}x{L}", [sym[k] for k in names_in], outs,
                         names_in, ["chi_out", "best", "chi_hat", "J_min"])
        Tc, s, n = self.st.T_c, ro.model.nu, ro.model.n
        in_shapes = {"chi": (n_ants, D), "Z": (L, n_ants, D), "u01": (L, n_ants, D),
                     "W": (L, n_ants, ro.Tp, ro.model.nw), "weights": (self.n_terms,),
                     "propagate": (1,), "V": (n_ants, Tc, s), "w_prop": (n_ants, ro.model.nw),
                     "x_hat": (n,), "u01_prop": (n_ants, D)}
        in_shapes |= {k: ro.sizes[k] for k in top}
        out_shapes = {"chi_out": (n_ants, D), "best": (D,), "chi_hat": (D,), "J_min": (1,)}
        return fn, in_shapes, out_shapes

    def _symbols(self, top: list[str]) -> dict[str, ca.MX]:
        """The Function's inputs (module docstring), in its input order; ``top``: the
        rollout's shared inputs the step takes as parameters."""
        ro, n_ants, L, D, nx = self.rollout, self.n_ants, self.L, self.D, self.nx
        sym = {"chi": ca.MX.sym("chi", D, n_ants), "Z": ca.MX.sym("Z", D, L * n_ants)}
        if self.resample:
            sym["u01"] = ca.MX.sym("u01", D, L * n_ants)
        if self.noise:
            sym["W"] = ca.MX.sym("W", ro.Tp * ro.model.nw, L * n_ants)
        for k in top:
            sym[k] = ca.MX.sym(k, int(np.prod(ro.sizes[k])))
        sym["weights"] = ca.MX.sym("weights", self.n_terms)
        sym["propagate"] = ca.MX.sym("propagate")
        sym["V"] = ca.MX.sym("V", self.st.T_c * ro.model.nu, n_ants)
        if nx:
            sym["w_prop"] = ca.MX.sym("w_prop", ro.model.nw, n_ants)
            sym["x_hat"] = ca.MX.sym("x_hat", ro.model.n)
        if self.resample:
            sym["u01_prop"] = ca.MX.sym("u01_prop", D, n_ants)
        return sym

    def _step_outputs(self, sym: dict[str, ca.MX], P: dict[str, ca.MX]) -> list[ca.MX]:
        """(chi_out, best, chi_hat, J_min) of one time step: the colony of this step, then the
        search over the whole augmented state, or over the state block and then the controls
        (``coupling = "sequential"``)."""
        ro, D, nx = self.rollout, self.D, self.nx
        W, u01, Z, w = sym.get("W"), sym.get("u01"), sym["Z"], sym["weights"]
        # the colony of this step: propagated from the previous one, or as given (k = 0);
        # short-circuit: only the branch taken is evaluated, and copied exactly
        flag = sym["propagate"]
        chi = ca.if_else(flag, self._propagated(sym, P), sym["chi"], True)
        if nx:  # the arrival cost's centre F(x_hat(k-1), u(k-1)), or as given (k = 0)
            x_prior = ro.model.F(sym["x_hat"], P["ua_prev"], ca.DM.zeros(ro.model.nw))
            P["x_prior"] = ca.if_else(flag, x_prior, P["x_prior"], True)
        if not self.sequential:
            p, J, b = self._search("cacc", slice(0, D), self._rollout(0, control_only=nx == 0),
                                   P, W, chi, Z, u01, w)
            return [p, b, self._output(p, J, b), ca.mmin(J)]
        est = {k: P[k] for k in _EST_PARAMS}
        px, Jx, bx = self._search("cacc_x", slice(0, nx), self._estimation, est, None, chi, Z,
                                  u01, w[0:2])
        x_hat = self._output(px, Jx, bx)
        pu, Ju, bu = self._search("cacc_u", slice(nx, D), self._rollout(2, control_only=True),
                                  dict(P, x0=x_hat), W, chi, Z, u01, w[2:])
        return [ca.vertcat(px, pu), ca.vertcat(bx, bu),
                ca.vertcat(x_hat, self._output(pu, Ju, bu)), ca.mmin(Ju)]

    def _propagated(self, sym: dict[str, ca.MX], P: dict[str, ca.MX]) -> ca.MX:
        """:class:`~.propagation.Propagation` of the colony ``chi`` (D, N) from the drawn
        steps ``V``, noise ``w_prop`` and uniforms ``u01_prop``; the carried point is
        already ant 0 (:meth:`propagate`)."""
        ro, nx, D, n_ants = self.rollout, self.nx, self.D, self.n_ants
        chi = sym["chi"]
        part = fg.propagate_controls(chi[nx:, :], sym["V"], P["u_prev"], ro.model.nu,
                                     self.st.control_propagation)
        if nx:  # eq. 9: the states through F with u(k-1) and process noise
            x = ro.model.F_map(n_ants)(chi[:nx, :], P["ua_prev"], sym["w_prop"])
            part = ca.vertcat(x, part)
        return fg.box_apply(part, self.box, slice(0, D), sym.get("u01_prop"))

    def _rollout(self, first_term: int, control_only: bool) -> Evaluate:
        """Cost terms ``first_term:`` of the rollout; the block is the whole augmented state
        (x0 = its state rows) or the controls alone (x0 = the shared ``x0`` parameter)."""
        ro, nx = self.rollout, self.nx
        s, Tc = ro.model.nu, self.st.T_c

        def held(U: ca.MX) -> ca.MX:
            """The T_c inputs of each ant (T_c s, N) over the horizon (T_p s, N): the last
            one held (no-op when T_c = T_p)."""
            if Tc == ro.Tp:
                return U
            return ca.vertcat(U, ca.repmat(U[(Tc - 1) * s:, :], ro.Tp - Tc, 1))

        def evaluate(part: ca.MX, W: ca.MX | None, P: dict[str, ca.MX]) -> ca.MX:
            args = dict(P)
            if control_only:
                args["U"] = held(part)
            else:
                args["x0"], args["U"] = part[:nx, :], held(part[nx:, :])
            if W is not None:
                args["W"] = W
            res = ro.function.call(args)
            return res[OUTPUTS[_TERMS_OUT]][first_term:self.n_terms, :]

        return evaluate

    def _estimation(self, part: ca.MX, W: ca.MX | None, P: dict[str, ca.MX]) -> ca.MX:
        """Innovation (eq. 14) and arrival-cost terms of the state block, (2, N)."""
        est = estimation_terms(self.rollout.model).map(self.n_ants)
        _, innovation, prior = est(part, *(P[k] for k in _EST_PARAMS))
        return ca.vertcat(innovation, prior)

    def _output(self, part: ca.MX, J: ca.MX, best: ca.MX) -> ca.MX:
        """Eq. 19 (or the best point, ``output="best"``)."""
        return best if self.st.output == "best" else fg.top_mean(part, J, self.st.N_t)

    def _search(self, name: str, rows: slice, evaluate: Evaluate, P: dict[str, ca.MX],
                W: ca.MX | None, chi: ca.MX, Z: ca.MX, u01: ca.MX | None,
                weights: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX]:
        """The l_max iterations on the block ``rows``: final ants (d, N), their J (1, N) and
        the best point (d, 1)."""
        n_ants, L = self.n_ants, self.L
        first, later = self._iteration_functions(name, rows, evaluate, P, W is not None,
                                                 int(weights.numel()))
        params = [*P.values(), weights]

        def cols(M: ca.MX, it: int) -> ca.MX:
            return M[:, it * n_ants:(it + 1) * n_ants]

        def noise(it: int) -> list[ca.MX]:
            return [cols(W, it)] if W is not None else []

        part, J, best, best_terms, sigma = first(chi[rows, :], *noise(0), *params)
        for it in range(1, L):
            u = [cols(u01[rows, :], it)] if u01 is not None else []
            part, J, best, best_terms, sigma = later(best, best_terms, sigma,
                                                     cols(Z[rows, :], it), *u, *noise(it),
                                                     *params)
        return part, J, best

    def _iteration_functions(self, name: str, rows: slice, evaluate: Evaluate,
                             P_outer: dict[str, ca.MX], noise: bool,
                             n_terms: int) -> tuple[ca.Function, ca.Function]:
        """The first iteration (evaluate the given ants) and a later one (sample first).

        Both return ``(part, J, best, best_terms, sigma)``: the rollout (an MX call) between
        the sampling and the ranking of :func:`~.fused_graph.iteration_parts`."""
        n_ants = self.n_ants
        d = rows.stop - rows.start
        P = {k: ca.MX.sym(k, v.size1(), v.size2()) for k, v in P_outer.items()}
        w = ca.MX.sym("weights", n_terms)
        W = ca.MX.sym("W", self.rollout.Tp * self.rollout.model.nw, n_ants) if noise else None
        extra = ([W] if noise else []) + [*P.values(), w]
        names = ["part_out", "J", "best_out", "best_terms_out", "sigma_out"]
        sample, score_first, score_later = fg.iteration_parts(
            name, n_ants, rows, n_terms, self.box, self.floor, self.resample)

        part0 = ca.MX.sym("part", d, n_ants)
        first = ca.Function(f"{name}_first", [part0, *extra],
                            [part0, *score_first(part0, evaluate(part0, W, P), w)],
                            ["part", *(["W"] if noise else []), *P, "weights"], names)
        best, terms_prev = ca.MX.sym("best", d), ca.MX.sym("best_terms", n_terms)
        sigma, Z = ca.MX.sym("sigma", d), ca.MX.sym("Z", d, n_ants)
        u01 = ca.MX.sym("u01", d, n_ants) if self.resample else None
        part = sample(best, sigma, Z, *([u01] if u01 is not None else []))  # eq. 18 sampling
        ins = [best, terms_prev, sigma, Z, *([u01] if u01 is not None else []), *extra]
        in_names = ["best", "best_terms", "sigma", "Z", *(["u01"] if u01 is not None else []),
                    *(["W"] if noise else []), *P, "weights"]
        later = ca.Function(
            f"{name}_iter", ins,
            [part, *score_later(part, evaluate(part, W, P), best, terms_prev, w)],
            in_names, names)
        return first, later
