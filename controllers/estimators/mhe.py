"""Moving-horizon estimation (Rao, Rawlings and Mayne 2003) on the shared discrete model.

At step k the MHE finds the state at the window's start and the process noise over the last N
steps that explain y(k-N)..y(k) best, weighed against the arrival cost (the prior of the
window's start), and returns the window's last state as x_hat(k|k). The NLP (whitened single
shooting, normalized cost, bounds) is in :mod:`.mhe_nlp`; it is built once, and every update
fills its parameter buffer and evaluates the solver.

One update (``MHE.update``):

1. slide: once the window is full, the oldest measurement leaves it; the arrival cost (x_bar,
   P) moves one step forward (``arrival``, below), the data and the warm start shift by one
   slot. Before that (k < N) the window grows: one NLP serves all sizes, the slots not yet in
   use are masked out (their measurement weight is 0, their bounds are infinite);
2. store y(k) and u(k-1) in the window's last slot in use;
3. solve from the warm start (the previous solution shifted: the start state moved to the
   previous estimate of the new start, the noises shifted, the newest noise 0);
4. accept the solution (solver success, finite, the window's states in the plausible box up
   to 1 % of its half-width, then clipped to it), or fall back to the EKF prediction
   ``x_hat = F(x_hat(k-1), u(k-1), 0)``, ``P = A P A' + Q`` (clipped to the box); fallbacks
   are counted in ``n_fallbacks``;
5. ``P``: the Laplace approximation of the estimate's covariance, ``D (J'J)^-1 D'`` with J the
   Jacobian of the whitened residuals and D that of x(k) (``covariance = "laplace"``; bounds
   are ignored in it), or the arrival cost's P (``"arrival"``: a covariance of x(k-N)).

Arrival cost (``arrival``), the choice every MHE must make:

- ``"filter"`` (default): the filtering update of Rao et al. -- when y(k-N) leaves the window,
  the prior of the new start is the MHE's own filtered estimate of the leaving state,
  predicted, ``x_bar = F(x_hat(k-N|k-N), u(k-N), 0)``, and P takes one EKF step (correction
  with y(k-N) in Joseph form, prediction with u(k-N)) linearized at the window's estimate of
  the leaving state. No measurement counts twice: for a linear model with Gaussian noise the
  estimate and ``P`` are exactly the Kalman filter's for any N (tested).
- ``"smoothed"``: x_bar = the previous window's estimate of the new start, the same P. The
  window's measurements then enter twice (through x_bar and in the window): not the Kalman
  filter on a linear plant, overconfident (fewer errors within 3 predicted std) and less
  accurate on the CSTR and the quadrotor, no better on the cart
  (``benchmarks/bench_estimators.py``).

Bounds, where the literature leaves a choice: the plausible state box (``state_bounds``)
``"soft"`` by default (an exterior quadratic penalty of weight ``box_weight`` on the
box-scaled states, as the NMPC's: see :mod:`.mhe_nlp`), ``"hard"`` (constraints, solved with
qpOASES unless ``qp_solver`` says otherwise) or ``"none"``. The box keeps the model's
evaluation where it is defined; on a good estimate it is never active. Noise bounds
``w_bound``, ``v_bound`` in standard deviations, off by default: the plants' Gaussian noise
is unbounded, so a bound misstates the truth, may make a window with an outlier infeasible
and costs QP iterations (``v_bound = 1.7320508`` is the exact support of uniform noise).
``q_scale``, ``r_scale`` and ``q_floor`` mean what they mean for the EKF.

Solver (``solver``): ``"sqp"`` (default) -- CasADi's sqpmethod, warm-started: a few
iterations per update, each cheap because the QP is small and dense. QP solver
(``qp_solver``, default None): qrqp where the QP has only simple bounds (the default soft
box), qpOASES where it has inequality rows (hard box, ``v_bound``), because qrqp's active
set cycled on the cart once the hard box became active (14 of 800 updates failed, one took
0.15 s; none with qpOASES).
Its Hessian (``hessian``): ``"exact"`` (default), convexified by eigenvalue reflection
(``convexify_strategy = "eigen-reflect"``), so every QP is convex; or ``"gauss-newton"``
(always positive definite, but linear convergence: on the cart, where the residuals stay
large, it needed ~8 iterations per update and hit the limit in ~8 % of them, against ~2.7
and none for the exact Hessian). The line search backtracks up to 20 times (CasADi's 3 let
the iterates cycle). ``"ipopt"``: interior point, exact Hessian, warm-started: as reliable,
several times slower per update. A solve is accepted when the solver reports success (for
sqpmethod also "search direction too small": a step below 1e-10 standard deviations, checked
against a tight IPOPT solve) and the result is finite.

Construction in ``build`` (the NLP, the solver, the arrival and prediction Functions of
:mod:`.mhe_arrival`, all buffered); ``reset`` restores x_hat0, P0 and an empty window (no
allocation beyond a few small copies). Randomness: none (the Generator passed to ``reset``
is not used).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.compute.limits import NLP_BYTES_PER_INSTRUCTION, check_horizon
from nmpcbench.controllers.estimators.mhe_arrival import arrival_step, ekf_predict, sqrt_psd
from nmpcbench.controllers.estimators.mhe_nlp import MheNlp, build_mhe_nlp, noise_factor
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem, check_measurement
from nmpcbench.plugins.validation import check_choices, integer, nonnegative, positive

SOLVERS = ("sqp", "ipopt")
QP_SOLVERS = ("qrqp", "qpoases", "osqp")
#: sqpmethod statuses accepted: converged, or a step below min_step_size (1e-10 in whitened
#: units; the estimate then agrees with a 1e-12-tolerance IPOPT solve to ~1e-7 std)
_SQP_OK = {"Solve_Succeeded", "Search_Direction_Becomes_Too_Small"}
#: sqpmethod's backtracking steps per iteration (CasADi's default 3 stalled Gauss-Newton on
#: the cart: the merit function rose and fell for hundreds of iterations)
_MAX_ITER_LS = 20
#: qrqp's iteration cap per QP variable and constraint (its default 1000 let a cycling active
#: set take half a second on the cart with hard state bounds)
_QP_ITER_PER_ROW = 10
#: a solution is accepted only if the window's states in use lie in the plausible box widened
#: by this fraction of its half-width (and are then clipped to it): a window whose bounds
#: misstate the noise (``v_bound`` on Gaussian data) once "converged" to x1 = 2730 m on the cart
_BOX_SLACK = 0.01
_IPOPT_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


class MHE:
    """Moving-horizon estimator on the shared discrete model (see module docstring)."""

    summary = "moving-horizon estimator (CasADi SQP over a window, EKF-updated arrival cost)"
    needs_true_state = False

    @dataclass(frozen=True)
    class Config:
        """window: N in steps. arrival: the arrival-cost update. arrival_scale: multiplies
        the arrival covariance in the cost (> 1 trusts the prior less; the recursion of P
        itself is unscaled). q_scale, r_scale, q_floor: as for the EKF (factors on Q and R;
        variance added to Q's diagonal, state units^2 per step). state_bounds, box_weight:
        the plausible box and the soft box's penalty (unit-free, on box-scaled states).
        w_bound, v_bound: bounds on the process and measurement noise in standard deviations
        (None: off). solver, qp_solver, hessian, max_iter, tol: the NLP solver (None: by the
        bounds, see the module docstring), its iteration limit and tolerance (on the
        whitened problem: in standard deviations). covariance: what ``P`` holds.
        solver_options: passed to CasADi's nlpsol (override the above)."""

        window: int = 10
        arrival: Literal["filter", "smoothed"] = "filter"
        arrival_scale: float = 1.0
        q_scale: float = 1.0
        r_scale: float = 1.0
        q_floor: float = 0.0
        state_bounds: Literal["soft", "hard", "none"] = "soft"
        box_weight: float = 1e4
        w_bound: float | None = None
        v_bound: float | None = None
        solver: Literal["sqp", "ipopt"] = "sqp"
        hessian: Literal["exact", "gauss-newton"] = "exact"
        qp_solver: Literal["qrqp", "qpoases", "osqp"] | None = None
        max_iter: int = 20
        tol: float = 1e-6
        covariance: Literal["laplace", "arrival"] = "laplace"
        solver_options: dict = field(default_factory=dict)

        def __post_init__(self) -> None:
            integer("mhe", "window", self.window, "give the window length N in steps (10 by "
                    "default)")
            check_choices(self, "mhe")
            positive("mhe", "arrival_scale", self.arrival_scale, "give a factor on the "
                     "arrival covariance (1 = the EKF's)")
            nonnegative("mhe", "q_scale", self.q_scale, "give a factor on the plant's process "
                        "noise covariance (1 = the true noise)")
            positive("mhe", "r_scale", self.r_scale, "give a factor on the plant's measurement "
                     "noise covariance (1 = the true noise)")
            nonnegative("mhe", "q_floor", self.q_floor, "give a variance in state units^2 per "
                        "step (0 = none)")
            positive("mhe", "box_weight", self.box_weight, "give the soft state box's penalty "
                     "rho (1e4 by default)")
            for key in ("w_bound", "v_bound"):
                positive("mhe", key, getattr(self, key), "give the bound in standard "
                         "deviations (e.g. 3), or leave it out for none")
            integer("mhe", "max_iter", self.max_iter, "give the solver's iteration limit per "
                    "update")
            positive("mhe", "tol", self.tol, "give the solver's tolerance (1e-6 by default)")

    def __init__(self, config: Config | None = None) -> None:
        self.config = config or self.Config()
        self.P: np.ndarray | None = None
        self.nlp: MheNlp | None = None

    # construction ---------------------------------------------------------------------------
    def build(self, problem: Problem) -> None:
        plant, model, c = problem.plant, problem.model, self.config
        std_v = np.asarray(plant.measurement_noise.std, float) * np.sqrt(c.r_scale)
        if np.any(std_v <= 0):
            raise ConfigError(
                f"mhe: plant {plant.name} ({plant.case}) has zero measurement noise on some "
                "output, so the measurement weights are infinite; use estimator 'true' for a "
                "noise-free full-state measurement")
        check_horizon("mhe", "window", c.window, problem,
                      bytes_per_instruction=NLP_BYTES_PER_INSTRUCTION, what="its NLP")
        n = model.n
        L = noise_factor(model.Q * c.q_scale + np.eye(n) * c.q_floor)
        self.nlp = nlp = build_mhe_nlp(
            model, int(c.window), L, np.diag(1.0 / std_v), plant.x_min, plant.x_max,
            box_weight=c.box_weight if c.state_bounds == "soft" else None,
            hard_box=c.state_bounds == "hard", v_bound=c.v_bound)
        self._solve, self._accepted = _make_solver(nlp, c)
        self._post = Buffered(nlp.post)  # (z, p, e) -> (X, P of the slot e selects)
        self._e = np.zeros(nlp.N + 1)
        Q, R = L @ L.T, np.diag(std_v**2)
        self._arrival = Buffered(arrival_step(model, Q, R, c.arrival, c.arrival_scale))
        self._predict = Buffered(ekf_predict(model, Q))
        self.n, self.m, self.N = n, model.ny, nlp.N
        self.x_min, self.x_max = plant.x_min, plant.x_max
        slack = _BOX_SLACK * (plant.x_max - plant.x_min) / 2  # what the soft box lets through
        self._lo, self._hi = plant.x_min - slack, plant.x_max + slack
        self._u0 = plant.u0.astype(float).copy()
        self._x0, self._P0 = plant.x_hat0.astype(float).copy(), plant.P0.copy()
        self._S0 = sqrt_psd(self._P0 * c.arrival_scale)
        # the solver's inputs: (x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0), filled in place
        z0, p, lbx, ubx, lbg, ubg, lam_x, lam_g = (a.reshape(-1) for a in self._solve.inputs)
        self._z, self._p, self._lam_x, self._lam_g = z0, p, lam_x, lam_g
        self._lbg, self._ubg = lbg, ubg
        wb = np.inf if c.w_bound is None else float(c.w_bound)
        lbx[:], ubx[:] = -np.inf, np.inf
        lbx[nlp.xi], ubx[nlp.xi] = -wb, wb
        self._Y = p[nlp.p_Y].reshape(nlp.N + 1, nlp.m)  # views into the parameter buffer
        self._U = p[nlp.p_U].reshape(nlp.N, nlp.s)
        self._mask, self._xbar = p[nlp.p_mask], p[nlp.p_xbar]
        self._S = p[nlp.p_S].reshape(n, n).T  # column-major in p: S[i, j] = p[j n + i]
        self._xi = z0[nlp.xi].reshape(nlp.N, nlp.r)
        # multipliers shift with their slots; the newest slot's start at 0
        self._shift_z, self._keep_z = _shift(np.arange(nlp.nz), [np.arange(
            n + i * nlp.r, n + (i + 1) * nlp.r) for i in range(nlp.N)])
        self._shift_g, self._keep_g = _shift(np.arange(nlp.ng), list(nlp.g_slot))

    def reset(self, rng: np.random.Generator) -> None:
        self._p[:] = 0.0
        self._U[:] = self._u0
        self._xbar[:] = self._x0
        self._S[...] = self._S0
        self._z[:] = 0.0  # zeta = 0 (x_0 = x_bar), no noise
        self._lam_x[:] = 0.0
        self._lam_g[:] = 0.0
        self._lbg[:], self._ubg[:] = -np.inf, np.inf
        self._X = np.tile(self._x0, (self.N + 1, 1))  # last accepted window trajectory
        self._Xf = np.tile(self._x0, (self.N + 1, 1))  # x_hat(j|j) of the window's slots
        self.P_arrival = self._P0.copy()
        self.x_hat = self._x0.copy()
        self.P = self._P0.copy()
        self.used = 0  # slots in use
        self.n_fallbacks = 0
        self.n_solves = 0
        self.status, self.iterations, self.cost = "", 0, np.nan

    # one update ------------------------------------------------------------------------------
    def update(self, k: int, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        y = check_measurement(y, self.m, k, "MHE")
        nlp, N = self.nlp, self.N
        if self.used == N + 1:  # 1. slide the window by one step
            self._slide()
        else:  # ... or grow it by one slot
            i = self.used
            self.used += 1
            self._mask[i] = 1.0
            self._lbg[nlp.g_slot[i]] = -nlp.g_bound
            self._ubg[nlp.g_slot[i]] = nlp.g_bound
        i = self.used - 1
        self._Y[i] = y  # 2. the newest data
        if i > 0:  # the slots not yet in use hold the newest input (a physical rollout)
            self._U[i - 1:] = u_prev
        self._solve()  # 3. solve
        z, f, _, lam_x, lam_g, _ = self._solve.outputs
        ok, self.status, self.iterations = self._check()
        self.n_solves += 1
        x_prev, P_prev = self.x_hat, self.P
        if ok:
            self._e[:] = 0.0
            self._e[i] = 1.0
            X, P = self._post.call(z.reshape(-1), self._p, self._e)
            X = X.T  # (N + 1, n)
            ok = bool(np.all(X[: i + 1] >= self._lo) and np.all(X[: i + 1] <= self._hi))
            if not ok:
                self.status = "left the plausible box"
        if ok:  # 4. accept: estimate from the solution, warm start from it next time
            self._z[:] = z.reshape(-1)
            self._lam_x[:] = lam_x.reshape(-1)
            self._lam_g[:] = lam_g.reshape(-1)
            self._X = np.clip(X, self.x_min, self.x_max)
            self.x_hat = self._X[i].copy()
            self.cost = 2.0 * float(f.reshape(-1)[0])
            # 5. the covariance of the estimate (or of the window's start)
            self.P = P.copy() if self.config.covariance == "laplace" else self.P_arrival.copy()
        else:  # ... or fall back to the EKF prediction from the last estimate
            self.n_fallbacks += 1
            if k > 0:
                x_pred, P_pred = self._predict.call(x_prev, P_prev, u_prev)
                self.x_hat = np.clip(x_pred, self.x_min, self.x_max)
                self.P = P_pred.copy()
        self._Xf[i] = self.x_hat
        return self.x_hat.copy()

    def _check(self) -> tuple[bool, str, int]:
        """Accepted?, solver status, iterations of the last solve."""
        try:
            stats = self._solve.stats()
        except RuntimeError:  # CasADi could not name the return status
            stats = {"return_status": "unknown (no stats)"}
        finite = all(np.all(np.isfinite(a)) for a in self._solve.outputs[:3])
        return (self._accepted(stats) and finite, str(stats.get("return_status", "unknown")),
                int(stats.get("iter_count", -1)))

    def _slide(self) -> None:
        """Move the window one step: arrival cost, data, warm start (module docstring, 1)."""
        nlp, c = self.nlp, self.config
        # arrival cost of the new start: P by one EKF step, x_bar (by ``arrival``), S = chol P,
        # and the warm start's zeta = S^-1 (x_hat(new start) - x_bar): one compiled call
        P, x_bar, S, zeta = self._arrival.call(self._X[0], self._Xf[0], self._X[1],
                                               self.P_arrival, self._U[0])
        self.P_arrival = P.copy()
        self._xbar[:] = x_bar
        if np.all(np.isfinite(S)):
            self._S[...] = S
            self._z[: self.n] = zeta
        else:  # P only semidefinite: the eigenvalue square root, start at x_bar
            self._S[...] = sqrt_psd(self.P_arrival * c.arrival_scale)
            self._z[: self.n] = 0.0
        self._Y[:-1] = self._Y[1:]
        self._U[:-1] = self._U[1:]
        # warm start: the noises shifted, the newest 0
        if nlp.r:
            self._xi[:-1] = self._xi[1:]
            self._xi[-1] = 0.0
        self._X[:-1] = self._X[1:]
        self._Xf[:-1] = self._Xf[1:]
        self._lam_x[:] = self._lam_x[self._shift_z] * self._keep_z
        self._lam_g[:] = self._lam_g[self._shift_g] * self._keep_g


def _make_solver(nlp: MheNlp, c: MHE.Config) -> tuple[Buffered, Callable[[dict], bool]]:
    """The buffered NLP solver for ``c.solver`` and its acceptance predicate."""
    if c.solver == "ipopt":
        ipopt: dict[str, Any] = {
            "print_level": 0, "sb": "yes", "max_iter": int(c.max_iter), "tol": c.tol,
            "acceptable_tol": 1e3 * c.tol, "mu_init": 1e-4, "warm_start_init_point": "yes",
            "warm_start_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6,
            "warm_start_slack_bound_push": 1e-6}
        fn = ca.nlpsol("mhe_ipopt", "ipopt", nlp.nlp,
                       {"ipopt": ipopt, "print_time": False, "error_on_fail": False,
                        "calc_lam_p": False})
        return Buffered(fn, "interpreted"), lambda st: st.get("return_status") in _IPOPT_OK
    qp = c.qp_solver or ("qpoases" if nlp.ng else "qrqp")
    qp_opts: dict[str, Any] = {
        "qrqp": {"print_iter": False, "print_header": False, "print_info": False,
                 "max_iter": _QP_ITER_PER_ROW * (nlp.nz + nlp.ng)},
        "qpoases": {"printLevel": "none", "sparse": True},
        "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polish": False}},
    }[qp]
    opts: dict[str, Any] = {"qpsol": qp, "qpsol_options": {**qp_opts, "error_on_fail": False},
            "max_iter": int(c.max_iter), "tol_pr": c.tol, "tol_du": c.tol,
            "max_iter_ls": _MAX_ITER_LS, "print_header": False, "print_iteration": False,
            "print_status": False, "print_time": False, "error_on_fail": False,
            "calc_lam_p": False}
    if c.hessian == "gauss-newton":
        opts["hess_lag"] = nlp.hess_gn
    else:
        opts["convexify_strategy"] = "eigen-reflect"
    opts.update(c.solver_options)
    fn = ca.nlpsol(f"mhe_sqp_{qp}", "sqpmethod", nlp.nlp, opts)
    return Buffered(fn, "interpreted"), lambda st: st.get("return_status") in _SQP_OK


def _shift(index: np.ndarray, slots: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Gather indices and a 0/1 mask that move every slot's entries one slot back (slot i
    takes slot i + 1's) and zero the last slot; entries outside the slots stay."""
    idx, keep = index.copy(), np.ones(index.size)
    for a, b in itertools.pairwise(slots):
        idx[a] = b
    if slots:
        keep[slots[-1]] = 0.0
    return idx, keep
