"""NLP solvers for the NMPC problem, chosen by config, built once by ``NMPC.build``.

- ``ipopt``: interior point (exact Hessian from the SX graph). Warm-started from the shifted
  previous solution *with* its multipliers, a small initial barrier (``mu_init``) and
  ``warm_start_init_point``; that cuts the iterations per closed-loop solve roughly in half.
  Also the fallback of every other solver (:mod:`.chain`).
- ``sqp``: CasADi's ``sqpmethod`` (exact Hessian, no convexification: ``regularize`` slowed
  the CSTR from 4 to >100 iterations and the ``eigen-*`` strategies failed inside CasADi 3.8
  on this layout; so osqp, which needs a convex QP, fails on the quadrotor, whose gyroscopic
  terms make the Lagrangian's Hessian indefinite, and so do daqp and highs, which need a
  convex QP too; qrqp, qpoases and hpipm cope), with a QP solver: ``qrqp`` (active set,
  default), ``osqp``, ``qpoases`` or ``hpipm`` (Riccati-based interior point; needs the stage
  layout of :mod:`.ocp`, which is passed to it as ``N, nx, nu, ng``).
- ``rti``: the real-time iteration: one SQP step per control step from the shifted previous
  solution (Diehl et al. 2005); the iterate is used whether or not it is converged.
- ``fatrop``: the structure-exploiting interior point for optimal control (Vanroye et al.
  2023), shipped with CasADi >= 3.6. It gets the stage structure of :mod:`.ocp` (``N, nx, nu,
  ng``: stage sizes of the augmented state z, the rate w and no path constraints; the gap
  constraints ``z_{i+1} - phi(z_i, w_i)`` come first in each stage, as fatrop's manual
  structure detection wants). CasADi's interface passes it a primal warm start only (no
  multipliers: fatrop's options ``warm_start_init_point`` and friends are not accepted), so
  warm solves start with a small barrier ``mu_init = 1e-4`` and ``bound_push = 1e-6`` (the
  same as IPOPT's warm start; smaller barriers cut iterations further but leave less room
  when the active set changes).

``hessian = "gauss-newton"`` (sqp, rti): the ``hess_lag`` of :func:`.ocp.gauss_newton_hessian`
instead of the exact Hessian (positive semi-definite, so osqp works too); fatrop accepts no
``hess_lag`` and keeps its exact Hessian. ``dual_tol = "scaled"`` (sqp, rti): ``tol_du = tol *
ocp.cost_scale`` (``tol_pr`` stays ``tol``).

Every solver gets the NLP with its common subexpressions shared (:func:`shared_nlp`): the same
numbers, a smaller Jacobian where the model repeats itself (RK4).

``jacobian`` (sqp, rti): how CasADi's algorithmic differentiation builds the constraint
Jacobian of the SQP's ``nlp_jac_fg`` (:func:`jacobian_mode`). ``"auto"`` (default) builds it in
forward and in reverse mode and takes reverse where it needs at most :data:`REVERSE_GAIN` of
forward mode's instructions, else CasADi's own choice; ``"casadi"`` leaves the choice to
CasADi's heuristic (forward on every OCP here); ``"forward"``, ``"reverse"`` force one. The
multiple-shooting gaps ``z_{i+1} - phi(z_i, w_i)``
have as many rows per stage as z has entries, but ``phi`` depends on u(k+i-1) and the rate w_i
through their sum only, so forward mode pushes ``n + 2 nu`` directions per stage through the
model and reverse mode ``n`` (plus the trivial input rows): on do-mpc's CSTR (RK4 x 2, horizon
20) 65.9 k -> 42.1 k instructions, the Jacobian's time -36 %. The same derivatives to rounding
(1e-14 on that OCP).

A solve is *accepted* when the solver reports success (IPOPT: also "solved to acceptable
level"; RTI: its single QP step succeeded) and the result is finite; otherwise the controller
falls back (see :mod:`nmpcbench.controllers.nmpc.chain`). SQP's
``Search_Direction_Becomes_Too_Small`` is accepted too when the point it returns is primal
feasible (within ``tol``): a zero QP step at a feasible point is a KKT point of the NLP (the
QP's stationarity at d = 0 is the NLP's). ``sqpmethod`` reports it at active state constraints,
whose large multipliers keep its dual residual above ``tol`` although the point solves the NLP
(checked against IPOPT, to the tolerance, in ``tests/test_constraints.py``).

Reading a solver's statistics (status, iterations) from Python costs about 10 us, as much as
the rest of the step's bookkeeping. With ``stats = "on_failure"`` the ``sqp`` and ``fatrop``
solvers are built with ``error_on_fail``: a failed solve raises, a successful one needs no
statistics, and they are read only after a failure (successful steps then record the status
``"Solve_Succeeded"`` and ``iter = -1``). IPOPT (whose "acceptable level" is a success of ours
only) and RTI (whose single iteration always ends at the iteration limit) read them always.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca

from nmpcbench.compute.codegen import compile_library
from nmpcbench.controllers.nmpc.ocp import Ocp, gauss_newton_hessian
from nmpcbench.core import checking

SOLVERS = ("ipopt", "sqp", "rti", "fatrop")
QP_SOLVERS = ("qrqp", "osqp", "qpoases", "hpipm")
HESSIANS = ("exact", "gauss-newton")
JACOBIANS = ("auto", "casadi", "forward", "reverse")
#: ``jacobian = "auto"`` takes reverse mode where it needs at most this fraction of forward
#: mode's instructions: on the shipped (Euler) OCPs the two modes differ by 0-11 %, within the
#: timing noise of a Jacobian that is a small part of their step, and they keep CasADi's own
#: choice (the same numbers as before); on RK4 models without constraint rows reverse mode
#: needs ~0.64 of them (do-mpc's CSTR)
REVERSE_GAIN = 0.8
#: SX's ``ad_weight`` of each forced mode (0: forward, 1: reverse)
_AD_WEIGHT = {"forward": 0.0, "reverse": 1.0}

_IPOPT_OK = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
_RTI_OK = {"Solve_Succeeded", "Maximum_Iterations_Exceeded"}


@dataclass(frozen=True, eq=False)
class NlpSolver:
    """A built ``nlpsol`` and how to read its result.

    Attributes:
        name: ``"ipopt"``, ``"sqp"``, ``"rti"`` or ``"fatrop"``.
        fn: the CasADi Function ``(x0, p, lbx, ubx, lbg, ubg, lam_x0, lam_g0) ->
            (x, f, g, lam_x, lam_g, lam_p)``.
        accepted: ``accepted(stats)``: did the solve succeed (by the solver's own report)?
        raises_on_failure: built with ``error_on_fail``: a solve that returns succeeded, and
            its statistics need not be read (module docstring).
        stall_tol: accept a stalled SQP (``Search_Direction_Becomes_Too_Small``) whose result
            is primal feasible within this tolerance (None: never; module docstring).
    """

    name: str
    fn: ca.Function
    accepted: Callable[[dict], bool]
    raises_on_failure: bool = False
    stall_tol: float | None = None


def _qp_options(qp_solver: str, ocp: Ocp) -> dict[str, Any]:
    if qp_solver == "qrqp":
        return {"print_iter": False, "print_header": False, "print_info": False,
                "error_on_fail": False}
    if qp_solver == "osqp":
        return {"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8,
                         "polish": True, "max_iter": 4000}, "error_on_fail": False,
                "warm_start_primal": True}
    if qp_solver == "qpoases":
        return {"printLevel": "none", "sparse": True, "error_on_fail": False}
    # hpipm: the stage structure of the OCP
    return {**ocp.structure, "hpipm": {"mode": "balance", "iter_max": 100},
            "error_on_fail": False}


def make_solver(
    ocp: Ocp, solver: str, qp_solver: str, max_iter: int, tol: float, warm: bool,
    extra: dict[str, Any] | None = None, stats: str = "always", hessian: str = "exact",
    dual_tol: str = "absolute", eval_path: str = "interpreted", jacobian: str = "casadi",
) -> NlpSolver:
    """The CasADi ``nlpsol`` ``solver`` for ``ocp`` (see the module docstring).

    Args:
        ocp: the built problem.
        solver: one of :data:`SOLVERS`; qp_solver: one of :data:`QP_SOLVERS` (sqp, rti).
        max_iter: iteration limit (RTI: always one iteration); tol: convergence tolerance.
        warm: the solves start from a shifted previous solution (warm-start settings).
        extra: further ``nlpsol`` options; a dict under the key ``"ipopt"`` or ``"fatrop"``
            goes to that solver's own options; one under ``"qpsol_options"`` (sqp, rti) is
            merged into the QP solver's options, a level deep (``{"hpipm": {"mode":
            "speed"}}`` changes one HPIPM option and keeps the stage structure).
        stats: ``"always"`` or ``"on_failure"`` (module docstring).
        hessian: ``"exact"`` or ``"gauss-newton"`` (sqp and rti; module docstring).
        dual_tol: ``"absolute"`` (sqp's ``tol_du = tol``) or ``"scaled"`` (``tol *
            ocp.cost_scale``; module docstring).
        eval_path: how the solver evaluates the NLP's functions: ``"interpreted"`` (CasADi's
            virtual machine), ``"compiled"`` or ``"auto"`` (:func:`compiled_nlpsol`).
        jacobian: one of :data:`JACOBIANS`, the AD mode of the constraint Jacobian (sqp, rti;
            module docstring, :func:`jacobian_mode`).
    """
    extra = dict(extra or {})
    derived = _derived(ocp)
    nlp = derived["nlp"]
    raises = stats == "on_failure" and solver in ("sqp", "fatrop")
    base: dict[str, Any] = {"print_time": False, "error_on_fail": raises}
    if hessian == "gauss-newton" and solver in ("sqp", "rti"):  # fatrop takes no hess_lag
        base["hess_lag"] = gauss_newton_hessian(ocp)
    if solver == "ipopt":
        ipopt: dict[str, Any] = {"print_level": 0, "sb": "yes", "max_iter": int(max_iter),
                                 "tol": tol, "acceptable_tol": 1e3 * tol}
        if warm:
            ipopt.update(mu_init=1e-4, warm_start_init_point="yes",
                         warm_start_bound_push=1e-6, warm_start_mult_bound_push=1e-6,
                         warm_start_slack_bound_push=1e-6)
        ipopt.update(extra.pop("ipopt", {}))
        fn = _nlpsol("nmpc_ipopt", "ipopt", nlp, ocp, {**base, "ipopt": ipopt, **extra}, eval_path)
        return NlpSolver("ipopt", fn, lambda st: st.get("return_status") in _IPOPT_OK)
    if solver == "fatrop":
        fatrop: dict[str, Any] = {"print_level": 0, "max_iter": int(max_iter), "tol": tol}
        if warm:
            fatrop.update(mu_init=1e-4, bound_push=1e-6)
        fatrop.update(extra.pop("fatrop", {}))
        opts = {**base, "structure_detection": "manual", **ocp.structure, "fatrop": fatrop,
                **extra}
        fn = _nlpsol("nmpc_fatrop", "fatrop", nlp, ocp, opts, eval_path)
        return NlpSolver("fatrop", fn, lambda st: bool(st.get("success")), raises)
    qp_opts = _qp_options(qp_solver, ocp)
    for key, value in extra.pop("qpsol_options", {}).items():  # merged, a level deep
        qp_opts[key] = ({**qp_opts[key], **value} if isinstance(value, dict)
                        and isinstance(qp_opts.get(key), dict) else value)
    opts = {
        **base, "qpsol": qp_solver, "qpsol_options": qp_opts,
        "max_iter": 1 if solver == "rti" else int(max_iter), "tol_pr": tol,
        "tol_du": tol * ocp.cost_scale if dual_tol == "scaled" else tol,
        "print_header": False, "print_iteration": False, "print_status": False,
        "convexify_strategy": "none",
        **_jacobian_options(_mode(derived, jacobian)),
        **extra,
    }
    if solver == "rti":
        opts["min_iter"] = 1
    fn = _nlpsol(f"nmpc_{solver}_{qp_solver}", "sqpmethod", nlp, ocp, opts, eval_path)
    if solver == "rti":
        return NlpSolver("rti", fn, lambda st: st.get("return_status") in _RTI_OK)
    return NlpSolver("sqp", fn, lambda st: bool(st.get("success")), raises, stall_tol=tol)


#: per built OCP, what every solver on it shares: the NLP with its subexpressions shared
#: (:func:`shared_nlp`) and the Jacobian modes chosen (:func:`jacobian_mode`); an NMPC builds
#: several solvers on one OCP (the continuation, the retries), each would derive them again
_PER_OCP: weakref.WeakKeyDictionary[Ocp, dict[str, Any]] = weakref.WeakKeyDictionary()


def _derived(ocp: Ocp) -> dict[str, Any]:
    """``ocp``'s entry of :data:`_PER_OCP` (made on first use)."""
    d = _PER_OCP.get(ocp)
    if d is None:
        d = _PER_OCP[ocp] = {"nlp": shared_nlp(ocp.nlp), "modes": {}}
    return d


def _mode(derived: dict[str, Any], jacobian: str) -> str:
    """:func:`jacobian_mode` of the shared NLP, once per OCP and requested mode; CasADi's
    choice, unmade, in a study's dry run (:mod:`nmpcbench.core.checking`: no configuration
    makes the choice fail, and the runs make it)."""
    if jacobian == "auto" and checking.active():
        return "casadi"
    modes = derived["modes"]
    if jacobian not in modes:
        modes[jacobian] = jacobian_mode(derived["nlp"], jacobian)
    return modes[jacobian]


def jacobian_mode(nlp: dict[str, Any], mode: str = "auto") -> str:
    """The AD mode of the constraint Jacobian for ``nlp`` (``{"x", "p", "f", "g"}``): ``mode``
    itself unless ``"auto"``; then ``"reverse"`` where reverse mode builds ``nlp_jac_fg`` (of
    the graph the solver gets, :func:`shared_nlp`) in at most :data:`REVERSE_GAIN` of forward
    mode's instructions, else ``"casadi"`` (module docstring). Builds both Jacobians once:
    <= 0.1 s of CPU on the largest shipped OCP."""
    if mode != "auto":
        return mode
    if not isinstance(nlp["g"], ca.SX):
        return "casadi"
    fn = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    # what sqpmethod's nlp_jac_fg evaluates: the cost, its gradient, g and its Jacobian
    outs = ["f", "grad:f:x", "g", "jac:g:x"]
    size = {m: fn.factory(f"jac_{m}", ["x", "p"], outs, {}, _ad_options(m)).n_instructions()
            for m in _AD_WEIGHT}
    return "reverse" if size["reverse"] <= REVERSE_GAIN * size["forward"] else "casadi"


def _ad_options(mode: str) -> dict[str, Any]:
    """The Jacobian's options (CasADi's ``factory``) that force ``mode`` (none: CasADi's)."""
    if mode == "casadi":
        return {}
    return {"helper_options": {"ad_weight": _AD_WEIGHT[mode]}}


def _jacobian_options(mode: str) -> dict[str, Any]:
    """``sqpmethod``'s options that build its ``nlp_jac_fg`` in ``mode``."""
    ad = _ad_options(mode)
    return {"specific_options": {"nlp_jac_fg": ad}} if ad else {}


def shared_nlp(nlp: dict[str, Any]) -> dict[str, Any]:
    """``nlp`` with the common subexpressions of its cost and constraints shared
    (:func:`casadi.cse`), where they are SX.

    The same operations on the same values, each computed once: the same numbers to the last
    bit (checked on every shipped case), and the Jacobian ``nlp_jac_fg`` that ``nlpsol``
    derives from it is smaller where the model repeats itself: on do-mpc's CSTR (RK4 with two
    substeps, horizon 20) 82 k -> 64 k instructions, -27 % of its time; on the shipped
    (Euler) cases the graphs have next to nothing to share. Costs 0.06 s on the largest
    shipped OCP (horizon 80).
    """
    if not all(isinstance(nlp[k], ca.SX) for k in ("f", "g")):
        return nlp
    return {**nlp, "f": ca.cse(nlp["f"]), "g": ca.cse(nlp["g"])}


def _nlpsol(name: str, plugin: str, nlp: dict[str, Any], ocp: Ocp, opts: dict[str, Any],
            eval_path: str) -> ca.Function:
    """``nlpsol`` of ``nlp`` (``ocp``'s, shared: :func:`shared_nlp`), compiled or not."""
    fn = ca.nlpsol(name, plugin, nlp, opts)
    return fn if eval_path == "interpreted" else compiled_nlpsol(fn, plugin, ocp, opts,
                                                                 eval_path)


def compiled_nlpsol(fn: ca.Function, plugin: str, ocp: Ocp, opts: dict[str, Any],
                    path: str = "auto") -> ca.Function:
    """``fn`` (an ``nlpsol`` of ``ocp.nlp`` built with ``plugin`` and ``opts``) rebuilt on
    compiled NLP functions, or ``fn`` itself where the interpreted path is taken.

    The functions the solver evaluates (``fn.get_function()``: for SQP ``nlp_fg``,
    ``nlp_jac_fg``, ``nlp_grad`` and ``nlp_hess_l``, the Gauss-Newton one where it was given)
    and the oracle ``nlp: (x, p) -> (f, g)`` are compiled into one cached library
    (:func:`nmpcbench.compute.codegen.compile_library`, ``-O1``: the Jacobian of a long
    horizon is megabytes of C, which ``-O2`` compiles for minutes, ``-O0`` into code no
    faster than CasADi's virtual machine); ``nlpsol`` given the library finds them there by
    name. The solver itself (its iterations, the QP, the line search) stays CasADi's, with the
    same options and statistics; only the evaluations run as machine code, which gives the
    same iterates up to the last bits of floating point (``codegen``'s module docstring).
    """
    nlp = ocp.nlp
    oracle = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"],
                         ["f", "g"])
    fns = [oracle, *(fn.get_function(n) for n in fn.get_function())]
    # named by the plugin, not the QP solver: sqp and rti on any QP share one library
    lib = compile_library(f"nmpc_{plugin}_nlp", fns, path, ("-O1", "-fPIC", "-shared"))
    if lib.path == "interpreted":
        return fn
    # every function it needs is in the library: its hess_lag among them, its Jacobian built
    # as ``specific_options`` said
    return ca.nlpsol(fn.name(), plugin, lib.library,
                     {k: v for k, v in opts.items() if k not in ("hess_lag", "specific_options")})
