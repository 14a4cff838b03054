"""Gradient NMPC on the shared discrete model, with an estimator chosen by name.

One control step (``NMPC.step``):

1. estimate: ``x_hat(k) = estimator.update(k, y(k), u(k-1))``;
2. the reference window r(k+1..k+N);
3. solve the OCP of :mod:`nmpcbench.controllers.nmpc.ocp` (eq. 5) from the warm start (the
   previous solution and multipliers shifted by one stage) with the initial stage
   ``z_0 = (x_hat(k), u(k-1))``; if the solver fails, retry with IPOPT from the same warm
   start (``retry = "ipopt"``; ``"exact-ipopt"``: first the SQP with the exact Hessian, then
   IPOPT, where the primary is the Gauss-Newton SQP);
4. accept the solution, or fall back: apply the next input of the last accepted plan
   (``fallback = "plan"``, i.e. the previous plan shifted), or hold the last input
   (``"hold"``, also once the plan is used up). Steps 3-4 are
   :class:`nmpcbench.controllers.nmpc.chain.SolverChain`; ``Step.info`` records the solver
   status, iterations, whether the primary solver failed, and ``source``: which produced the
   applied input (``primary``, ``exact_fallback``, ``ipopt_fallback``, ``plan_fallback`` or
   ``hold``);
5. apply the first planned input u(k).

The default solver is ``sqp`` (CasADi's ``sqpmethod``) with the Gauss-Newton Hessian of the
cost's least-squares residuals (``hessian = "gauss-newton"``,
:func:`.ocp.gauss_newton_hessian`: convex QPs with the stage structure), continued by the
exact-Hessian SQP from its iterate where it has not converged after ``continuation_after``
(10) iterations (``continuation = "exact"``, at most ``continuation_max_iter`` = 8 more,
``max_iter`` in all; the screening and the full solve alike). Gauss-Newton converges only
linearly where the optimum's residuals are large: on the non-minimum-phase tank's transient it
ran into its 30 iterations and the IPOPT retry in 21-22 of 600 steps, where the continuation
needs 1-3 Newton iterations and leaves 4-5 retries (``nmpc_notes.md``); ``"none"``: the
Gauss-Newton SQP to ``max_iter``), a dual tolerance scaled by the cost's curvature (``dual_tol
= "scaled"``: the absolute 1e-6 asked for steps of 1e-10 in the scaled variables), the
``hpipm`` QP solver (Riccati recursion on the stage structure), warm-started (the multipliers
of the bounds and rows an accepted full solution keeps strictly set to zero, ``warm_multipliers
= "complementary"``: HPIPM's and IPOPT's interior points return them ~1e-8, which the screening
solve's active-set qrqp read as ~160 active bounds, 400 ms per QP; ``"as_returned"``), with
IPOPT as the retry. Why: the exact Hessian is indefinite on the harder plants, where the line
search rejected its steps until the iteration limit and IPOPT retried; Gauss-Newton converges
where it did not, in the same or fewer iterations everywhere, to the same closed loop within
the tolerance. ``qp_solver = "qrqp"`` (CasADi's sparse active set) takes the same SQP
iterations at less CPU time per step where no plant constraint binds (CasADi's wheels build
HPIPM on BLASFEO's generic kernels), but where the L1 slacks of an active soft constraint enter
the QP it stops short of the SQP's tolerance and the SQP runs into its iteration limit, so it
is not the full problem's default. The screening solve's problem has no slacks: it runs on qrqp
(``screen_qp_solver = "qrqp"``, default; ``"same"``: on ``qp_solver``), which is faster there
on most shipped cases and changes no closed loop beyond the tolerance (measured in
``nmpc_notes.md``). ``hessian = "exact"`` and ``dual_tol = "absolute"`` remain options;
``scaling = "none"`` solves in physical units (the same OCP, for comparison). ``fatrop`` has
the smallest p95 step time on the long-horizon cases (a primal warm start, a few interior-point
iterations each step), SQP the smallest median elsewhere; ``rti`` one iteration per step; IPOPT
stays an option. The measurements: ``benchmarks/bench_nmpc_solvers.py``,
``bench_nmpc_cases.py`` and ``benchmarks/results/nmpc_notes.md``.

Defaults where the paper is silent: the horizon is Table 2's T_p on the paper's problems and
about two dominant time constants of the linearization on every other plant
(:func:`nmpcbench.controllers.linearization.default_horizon`); weights ``q = 1``, ``r = 1``
in the normalized units of :mod:`.ocp` (an error of one success band costs as much as an input
move across the whole input range); no effort term (``effort = 0``; the paper's J_CE pulls u
towards 0, which for the CSTR's coolant flow of ~100 l/min would bias the set point, so here the
effort term pulls towards ``u0`` unless ``effort_ref = "zero"``).

Constraints (the plant's state and output constraints, :mod:`nmpcbench.core.constraints`):
``constraints = "soft"`` (default) puts every one, hard or soft, into the OCP as an exact L1
penalty with slacks (``constraint_weight`` rho = 1e4 per constraint scale and step, above the
multipliers met on the shipped plants, so the plan keeps the constraints wherever it can),
which keeps the problem feasible whatever the estimate or a disturbance does; ``"hard"`` makes
them NLP constraints (state bounds as simple bounds), at the price of failed solves (and the
fallback) where they cannot be met; ``"as_declared"`` takes the plant's hard ones hard and its
soft ones soft; ``"none"`` ignores them (:mod:`nmpcbench.controllers.nmpc.ocp`).
With ``screening = "on"`` (default) each step first solves the problem without them and keeps
that plan where it satisfies every constraint: it is then the constrained problem's solution
too (:class:`nmpcbench.controllers.nmpc.ocp.Screen`), found on a problem without slacks or
inequality rows, which the QP solves in a fraction of the time. Only where the plan would
violate a constraint is the full problem solved (:mod:`nmpcbench.controllers.nmpc.chain`).
``"off"``: always the full problem. A constraint's own ``weight`` (the plant's or a study's,
``constraints = { T = { max = 140, kind = "soft", weight = 100 } }``) replaces
``constraint_weight`` for that constraint; general path constraints ``g(x, u)`` and terminal
constraints on x_N enter the same way (:mod:`nmpcbench.controllers.nmpc.ocp`).

Objective: ``objective = "tracking"`` (default, eq. 5), the name of one of the plant's
objectives (``"economic"``) or ``{ stage = "...", terminal = "..." }`` expressions over the
plant's signal names (:mod:`nmpcbench.core.objective`); the custom cost replaces the tracking
term, the rate, effort, soft-box and constraint terms stay. Such a cost is not a sum of squares,
so ``hessian = "gauss-newton"`` falls back to the exact Hessian (``describe()["hessian_used"]``
says which was used, and why).

``eval_path = "compiled"`` (or ``"auto"``: compiled where a C compiler works) evaluates the
primary and screening solvers' NLP functions as compiled code (cached,
:func:`.solvers.compiled_nlpsol`): the same iterations, each cheaper (the Jacobian of the
dynamics is most of an SQP iteration besides the QP), for a compile of tens of seconds per new
OCP at its first build on a machine. ``"interpreted"`` (default) compiles nothing. The IPOPT
retry always runs interpreted (it is rare).

``jacobian = "auto"`` (default) builds the SQP's constraint Jacobian in reverse mode where that
saves at least a fifth of the instructions of CasADi's own (forward) choice: RK4 models in an
OCP without constraint rows, i.e. the screening problem (do-mpc's CSTR: -36 % of the
Jacobian's time), the same derivatives to rounding (:func:`.solvers.jacobian_mode`); no
shipped (Euler) OCP qualifies, they keep CasADi's choice. ``"casadi"`` keeps it everywhere.

Multi-stage robust NMPC (``robust = { parameters = { alpha = [1.0, 1.05, 0.95] }, horizon =
1 }``, None by default): the OCP over do-mpc's scenario tree of :mod:`.multistage`, solved by
``robust.solver`` (SQP with the Gauss-Newton Hessian and the sparse QP solver qrqp by default,
or IPOPT; the tree has no stage structure for HPIPM) in the same chain with the IPOPT retry,
without screening; ``solver``, ``qp_solver`` and ``screening`` then do not apply
(``describe()`` gives what ran: ``solver_used``, ``qp_solver_used``, ``screening_used``). A
custom objective or a terminal constraint is refused with ``robust``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from nmpcbench.compute.codegen import EvalPath
from nmpcbench.compute.limits import NLP_BYTES_PER_INSTRUCTION, check_horizon
from nmpcbench.controllers.linearization import default_horizon
from nmpcbench.controllers.nmpc.chain import SolverChain
from nmpcbench.controllers.nmpc.multistage import (
    Robust,
    build_multistage,
    cold_guess,
    scenario_models,
)
from nmpcbench.controllers.nmpc.ocp import Ocp, OcpSpec, build_ocp, build_screen
from nmpcbench.controllers.nmpc.solvers import NlpSolver, make_solver
from nmpcbench.core.interfaces import Problem, Step
from nmpcbench.core.objective import Objective, objective_entries, resolve
from nmpcbench.plugins.estimating import Estimating
from nmpcbench.plugins.space import DeclaredSpace
from nmpcbench.plugins.validation import check_choices, in_range, integer, nonnegative, positive
from nmpcbench.plugins.weights import per_component

#: iteration limit per solve where ``max_iter`` is not given. SQP: on the five NMPC cases of
#: the Table 5 study (10 seeds each, quadrotor case 2 also with the particle filter) every
#: converged solve took at most 17 iterations, cold starts included, and every other one ran
#: to the old limit of 100 without converging: 30 hands those steps to the IPOPT retry after
#: a third of the work. With the default ``continuation = "exact"`` the limit bounds the
#: pair, which stops first: 10 Gauss-Newton (``continuation_after``) and at most 8 exact-Hessian
#: (``continuation_max_iter``) iterations, 18 in all; a larger ``max_iter`` alone does not
#: raise that (raise ``continuation_after`` / ``continuation_max_iter``).
MAX_ITER = {"sqp": 30, "rti": 1, "ipopt": 100, "fatrop": 100}


class NMPC:
    """Multiple-shooting NMPC (SQP, RTI, IPOPT or fatrop) with an EKF/UKF/PF/true estimator."""

    summary = ("gradient NMPC (CasADi multiple shooting; sqp | rti | ipopt | fatrop, IPOPT "
               "retry) + ekf/ukf/pf/true")
    #: default search space of ``tune = "default"`` (unit-free weights, horizon in steps)
    tune_space: ClassVar[DeclaredSpace] = {"q": (0.1, 100.0), "r": (1e-3, 10.0),
                                           "horizon": (3, 25)}

    @dataclass(frozen=True)
    class Config:
        """Weights are unit-free (see :mod:`nmpcbench.controllers.nmpc.ocp`); ``horizon`` in steps
        (None: Table 2's T_p, or from the plant); ``du_max`` in input units per step. Solvers,
        ``retry`` and ``stats``: :mod:`nmpcbench.controllers.nmpc.solvers` and the module
        docstring; ``constraints``, ``constraint_weight`` (rho of the L1 penalty per constraint
        scale and step), ``constraint_weight_sq`` and ``screening``: the module docstring;
        ``screen_qp_solver``: the screening solve's QP solver (``"same"``: ``qp_solver``);
        ``jacobian``: the AD mode of the SQP's constraint Jacobian (:mod:`.solvers`).
        ``robust``: ``{ parameters = { name = [values, nominal first] }, horizon = 1, solver =
        "sqp" | "ipopt" }``, multi-stage robust NMPC (:mod:`.multistage`); None: nominal."""

        horizon: int | None = None
        q: float | tuple[float, ...] = 1.0
        r: float | tuple[float, ...] = 1.0
        effort: float | tuple[float, ...] = 0.0
        effort_ref: Literal["u0", "zero"] = "u0"
        box_weight: float = 1e4
        bound_margin: float = 1e-6
        du_max: float | tuple[float, ...] | None = None
        solver: Literal["ipopt", "sqp", "rti", "fatrop"] = "sqp"
        qp_solver: Literal["qrqp", "osqp", "qpoases", "hpipm"] = "hpipm"
        screen_qp_solver: Literal["same", "qrqp", "osqp", "qpoases", "hpipm"] = "qrqp"
        max_iter: int | None = None
        hessian: Literal["exact", "gauss-newton"] = "gauss-newton"
        scaling: Literal["box", "none"] = "box"
        dual_tol: Literal["absolute", "scaled"] = "scaled"
        jacobian: Literal["auto", "casadi", "forward", "reverse"] = "auto"
        tol: float = 1e-6
        warm_start: Literal["shift", "none"] = "shift"
        retry: Literal["ipopt", "exact-ipopt", "none"] = "ipopt"
        continuation: Literal["exact", "none"] = "exact"
        continuation_after: int = 10
        continuation_max_iter: int = 8
        warm_multipliers: Literal["complementary", "as_returned"] = "complementary"
        stats: Literal["on_failure", "always"] = "on_failure"
        fallback: Literal["plan", "hold"] = "plan"
        constraints: Literal["soft", "hard", "as_declared", "none"] = "soft"
        constraint_weight: float = 1e4
        constraint_weight_sq: float = 1.0
        screening: Literal["on", "off"] = "on"
        objective: str | dict | Objective | None = None
        eval_path: EvalPath = "interpreted"
        solver_options: dict = field(default_factory=dict)
        robust: dict | None = None
        estimator: str = "auto"
        estimator_params: dict = field(default_factory=dict)

        def __post_init__(self) -> None:
            integer("nmpc", "horizon", self.horizon, "give the prediction horizon in steps, or "
                    "leave it out for Table 2's T_p (or one from the plant)")
            for key in ("q", "r", "effort"):
                nonnegative("nmpc", key, getattr(self, key), "give a unit-free weight (a number "
                            "or one per component; see nmpcbench.controllers.nmpc.ocp)")
            nonnegative("nmpc", "box_weight", self.box_weight, "give the soft state box's "
                        "penalty rho (1e4 by default)")
            in_range("nmpc", "bound_margin", self.bound_margin, "give the fraction of the "
                     "input range kept free inside each bound (1e-6 by default)", 0, 0.5,
                     hi_open=True)
            positive("nmpc", "du_max", self.du_max, "give the largest input change per step "
                     "in input units, or leave it out for none")
            integer("nmpc", "max_iter", self.max_iter, "give the solver's iteration limit per "
                    "step, or leave it out for the solver's default (MAX_ITER)")
            integer("nmpc", "continuation_after", self.continuation_after, "give the "
                    "Gauss-Newton SQP's iterations before the exact-Hessian SQP continues "
                    "(10 by default)")
            integer("nmpc", "continuation_max_iter", self.continuation_max_iter, "give the "
                    "exact-Hessian continuation's iteration limit (8 by default)")
            positive("nmpc", "tol", self.tol, "give the solver's convergence tolerance "
                     "(1e-6 by default)")
            check_choices(self, "nmpc")
            nonnegative("nmpc", "constraint_weight", self.constraint_weight, "give the L1 "
                        "penalty rho per constraint scale and step (1e4 by default)")
            nonnegative("nmpc", "constraint_weight_sq", self.constraint_weight_sq, "give the "
                        "quadratic slack weight (1 by default)")
            if self.robust is not None:
                Robust.parse(self.robust)

    def __init__(self, config: Config | None = None) -> None:
        self.config = c = config or self.Config()
        self.estimating = Estimating("nmpc", c.estimator, c.estimator_params)
        self.needs_true_state = False
        self.ocp = None
        self.objective: Objective | None = None

    # construction ---------------------------------------------------------------------------
    def build(self, problem: Problem) -> None:
        c, plant, model = self.config, problem.plant, problem.model
        horizon = default_horizon(problem) if c.horizon is None else c.horizon
        check_horizon("nmpc", "horizon", horizon, problem,
                      bytes_per_instruction=NLP_BYTES_PER_INSTRUCTION, what="its OCP")
        spec = _ocp_spec(c, problem, horizon)
        warm = c.warm_start == "shift"
        self.objective = spec.objective
        if c.robust is None:
            self.ocp = ocp = build_ocp(model, problem, spec)
            solver, qp_solver, screening = c.solver, c.qp_solver, c.screening
        else:  # the scenario tree: no stage structure, no screening (multistage docstring)
            robust = Robust.parse(c.robust)
            robust.check(plant, horizon)  # names and robust horizon, before any plant is built
            self.ocp = ocp = build_multistage(scenario_models(problem, robust), problem, spec,
                                              robust)
            solver, qp_solver, screening = robust.solver, "qrqp", "off"
        self._used = {"solver": solver, "qp_solver": qp_solver, "screening": screening}
        # a custom cost is no sum of squares: its Hessian is not Gauss-Newton's
        self.hessian = c.hessian if ocp.least_squares else "exact"
        max_iter = MAX_ITER[solver] if c.max_iter is None else c.max_iter
        # the exact-Hessian SQP continues an unconverged Gauss-Newton SQP (chain.Bound)
        # (max_iter bounds both together: the Gauss-Newton SQP's and the continuation's)
        first_iter = min(max_iter, c.continuation_after)
        cont_iter = min(c.continuation_max_iter, max_iter - first_iter)
        cont = (c.continuation == "exact" and solver == "sqp" and self.hessian != "exact"
                and c.robust is None and cont_iter >= 1)
        first_iter = first_iter if cont else max_iter

        def sqp(o, qp: str):  # the primary's kind on ``o``, continued where ``cont``
            first = make_solver(o, solver, qp, first_iter, c.tol, warm, c.solver_options,
                                c.stats, self.hessian, c.dual_tol, c.eval_path, c.jacobian)
            if not cont:
                return first
            # interpreted, as the IPOPT retry: it runs in few steps, and compiles nothing
            return first, make_solver(o, "sqp", qp, cont_iter, c.tol, warm,
                                      c.solver_options, c.stats, "exact", c.dual_tol,
                                      jacobian=c.jacobian)

        primary = sqp(ocp, qp_solver)
        retry = _retry_solvers(c, ocp, solver, qp_solver, self.hessian, max_iter, warm)
        red = build_screen(model, problem, spec, ocp) if screening == "on" else None
        screen_qp = qp_solver if c.screen_qp_solver == "same" else c.screen_qp_solver
        screen = None if red is None else (red, sqp(red.ocp, screen_qp))
        self.solver = (primary[0] if isinstance(primary, tuple) else primary).fn
        self.estimating.build(problem)
        self.needs_true_state = self.estimating.needs_true_state
        self.problem, self.N = problem, ocp.N
        self.u_min, self.u_max = plant.u_min, plant.u_max
        # initial guess: hold x_hat0 and u0 over the horizon
        if ocp.z_nodes is not None:
            guess = cold_guess(ocp, plant.x_hat0, plant.u0)
        else:
            guess = ocp.layout.hold(ocp.scale_z(plant.x_hat0, plant.u0))
        self.chain = SolverChain(ocp, primary, retry, c.fallback, warm, guess, screen, c.tol,
                                 complementary=c.warm_multipliers == "complementary")

    def reset(self, rng: np.random.Generator) -> None:
        self.estimating.reset(rng)
        self.u_prev = self.problem.plant.u0.copy()
        self.chain.reset()

    def describe(self) -> dict[str, Any]:
        out = asdict(self.config)
        out.update(self.estimating.describe())
        out.update(objective_entries(self.config.objective, None))
        if self.ocp is not None:
            out.update(horizon_used=self.ocp.N, Q=self.ocp.Q.tolist(), R=self.ocp.R.tolist(),
                       S=self.ocp.S.tolist(), n_var=self.ocp.n_var)
            if self.objective is not None:
                out.update(objective_entries(None, self.objective), hessian_used=self.hessian)
                if self.hessian != self.config.hessian:
                    out["hessian_note"] = ("the objective is not a sum of squares: the exact "
                                           "Hessian replaces Gauss-Newton")
            if self.ocp.z_nodes is not None:  # what runs on the tree, not the nominal options
                out.update(n_scenarios=int(self.ocp.z_nodes[-1].size), hessian_used=self.hessian,
                           **{f"{k}_used": v for k, v in self._used.items()})
        return out

    # one control step ----------------------------------------------------------------------
    def step(self, k: int, y: np.ndarray) -> Step:
        x_hat = self.estimating.update(k, y, self.u_prev)  # 1. estimate
        ref = self.problem.reference_window(k + 1, self.N, now=k).ravel()  # 2. reference
        u, info = self.chain.solve(x_hat, self.u_prev, ref)  # 3.-4. solve or fall back
        # 5. apply, in the bounds (IPOPT may overshoot by ~1e-9): np.clip's operation without
        # its Python wrapper, which costs more than the operation on a vector this short
        u = np.minimum(np.maximum(u, self.u_min), self.u_max)
        self.u_prev = u
        return Step(u=u, x_hat=x_hat, info=info)


def _ocp_spec(c: NMPC.Config, problem: Problem, horizon: int) -> OcpSpec:
    """The OCP's specification from the configuration (module docstring)."""
    plant, s, nc = problem.plant, problem.model.nu, len(problem.controlled)
    return OcpSpec(
        horizon=horizon, q=per_component(c.q, nc, "nmpc: q"),
        r=per_component(c.r, s, "nmpc: r"),
        s_effort=per_component(c.effort, s, "nmpc: effort"),
        u_ref=plant.u0.copy() if c.effort_ref == "u0" else np.zeros(s),
        box_weight=float(c.box_weight), bound_margin=float(c.bound_margin),
        du_max=None if c.du_max is None else per_component(c.du_max, s, "nmpc: du_max"),
        constraints=c.constraints, constraint_weight=float(c.constraint_weight),
        constraint_weight_sq=float(c.constraint_weight_sq), scaling=c.scaling,
        objective=resolve(plant, c.objective, "nmpc"),
    )


def _retry_solvers(c: NMPC.Config, ocp: Ocp, solver: str, qp_solver: str, hessian: str,
                   max_iter: int, warm: bool) -> list[NlpSolver]:
    """The retries from the same warm start: the exact-Hessian SQP (``retry =
    "exact-ipopt"`` after a Gauss-Newton SQP), then IPOPT (unless ``retry = "none"``)."""
    retry = []
    if c.retry == "exact-ipopt" and solver == "sqp" and hessian != "exact":
        retry.append(make_solver(ocp, "sqp", qp_solver, max_iter, c.tol, warm,
                                 c.solver_options, "always", "exact", c.dual_tol,
                                 jacobian=c.jacobian))
    if c.retry != "none" and solver != "ipopt":
        retry.append(make_solver(ocp, "ipopt", qp_solver, c.max_iter or MAX_ITER["ipopt"],
                                 c.tol, warm))
    return retry
