"""Collocation (implicit Runge-Kutta) discretization as an explicit symbolic expression.

One sampling interval ``dt`` is split into ``substeps`` elements of length ``h``. On each
element the state is a polynomial of degree ``degree`` through the element's start ``x`` and
the collocation points ``tau_1..tau_d`` of ``scheme`` (``casadi.collocation_points``:
``"radau"``, Radau IIA, order ``2 d - 1``, the end point is the last collocation point;
``"legendre"``, Gauss-Legendre, order ``2 d``, the end state is extrapolated). The unknowns
``Z = (X_1, .., X_d)`` solve the collocation equations

    G_r(Z) = C_0r x + sum_j C_jr X_j - h f(X_r, u) = 0,   r = 1..d,

with ``C_jr = l_j'(tau_r)`` the derivatives of the Lagrange basis on ``(0, tau_1, .., tau_d)``;
the element ends at ``x+ = sum_j D_j X_j`` with ``D_j = l_j(1)``.

The equations are not handed to a rootfinder (a rootfinder is an MX-only CasADi Function, and
every consumer -- the NMPC OCP, the batched rollouts of the sampling controllers, code
generation, the EKF/UKF Jacobians -- needs an SX expression). As acados' IRK integrator with a
fixed ``newton_iter``, the step is an explicit predictor (an Euler step to each collocation
point) followed by a fixed number :data:`NEWTON_ITER` of full Newton iterations
``Z <- Z - J(Z)^-1 G(Z)``, unrolled into the expression. The discrete model *is* that
expression, and its derivatives (``F_jac``, the OCP's Jacobians) are its exact derivatives.

:data:`NEWTON_ITER` was chosen by measurement (``benchmarks/bench_collocation.py``): on every
shipped plant at its sampling time, the residual of the collocation equations and the
difference to an exact (rootfinder, tolerance 1e-14) solution of the same equations after that
many iterations, on states and inputs sampled along open-loop runs from held-out seeds
(10000 and up), for Radau degree 1-3 and Gauss-Legendre degree 2. After 2 iterations the
Newton error reached 5 % of the collocation step's own discretization error (against CVODES)
on the worst plant; after 3 it is at most 8e-6 of it, and at most 1e-8 relative to the state
(mostly 1e-12 or below); a 4th iteration gains nothing measurable. The price: the step's
expression is 1.6-94x rk4's (``n_instructions``, degree 1-3; degree 2 on Van de Vusse: 3391
against 260).

Noise is handled as for ``rk4`` (:mod:`nmpcbench.core.model`): the drift is integrated, then
the interval's noise increment ``G sqrt(dt) w`` is added once.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from typing import Any

import casadi as ca
import numpy as np

from nmpcbench.core.errors import ConfigError

#: the collocation point families (``casadi.collocation_points``)
SCHEMES = ("radau", "legendre")
#: do-mpc's defaults (``collocation_type = "radau"``, ``collocation_deg = 2``)
DEFAULT_SCHEME = "radau"
DEFAULT_DEGREE = 2
#: largest degree accepted (casadi's tabulated points end at 9)
MAX_DEGREE = 9
#: Newton iterations after the predictor (module docstring: chosen by measurement)
NEWTON_ITER = 3


def options(degree: Any = None, scheme: Any = None) -> dict[str, Any]:
    """The canonical ``{"degree": d, "scheme": s}`` of a collocation model (defaults filled
    in); a ConfigError naming the key for a degree that is not a whole number in
    ``1..MAX_DEGREE`` or an unknown scheme."""
    degree = DEFAULT_DEGREE if degree is None else degree
    scheme = DEFAULT_SCHEME if scheme is None else scheme
    if (isinstance(degree, bool) or not isinstance(degree, int | np.integer)
            or not 1 <= int(degree) <= MAX_DEGREE):
        raise ConfigError(f"collocation: degree = {degree!r} must be a whole number in "
                          f"1..{MAX_DEGREE}")
    if scheme not in SCHEMES:
        raise ConfigError(f"collocation: scheme = {scheme!r} is unknown; use one of "
                          f"{list(SCHEMES)}")
    return {"degree": int(degree), "scheme": str(scheme)}


@cache
def coefficients(degree: int, scheme: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(tau (d+1,), C (d+1, d+1), D (d+1,))`` on ``(0, tau_1, .., tau_d)``: ``C[j, r] =
    l_j'(tau_r)`` and ``D[j] = l_j(1)`` for the Lagrange basis ``l_j`` (unitless, per unit
    element length)."""
    tau = np.append(0.0, ca.collocation_points(degree, scheme))
    d = degree
    C, D = np.zeros((d + 1, d + 1)), np.zeros(d + 1)
    for j in range(d + 1):
        p = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                p *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = p(1.0)
        dp = np.polyder(p)
        C[j] = [dp(t) for t in tau]
    for a in (tau, C, D):
        a.setflags(write=False)
    return tau, C, D


def equations(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, degree: int,
              scheme: str, Z: Any) -> tuple[Any, Any]:
    """``(G(Z), x_end(Z))``: the stacked collocation residuals (state units per element,
    ``n d``) and the element's end state for unknowns ``Z = (X_1, .., X_d)`` (module
    docstring), for an element of length ``h`` from ``x`` under the held input ``u``."""
    _, C, D = coefficients(degree, scheme)
    n = x.shape[0]
    X = [x] + [Z[r * n:(r + 1) * n] for r in range(degree)]
    G = []
    for r in range(1, degree + 1):
        xp = C[0, r] * X[0]
        for j in range(1, degree + 1):
            xp = xp + C[j, r] * X[j]
        G.append(xp - h * f(X[r], u))
    x_end = D[0] * X[0]
    for j in range(1, degree + 1):
        x_end = x_end + D[j] * X[j]
    return ca.vertcat(*G), x_end


def predictor(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, degree: int,
              scheme: str) -> Any:
    """The explicit start of the Newton iterations: an Euler step to each collocation point,
    ``X_r = x + tau_r h f(x, u)``."""
    tau, _, _ = coefficients(degree, scheme)
    fx = f(x, u)
    return ca.vertcat(*[x + tau[r] * h * fx for r in range(1, degree + 1)])


def newton(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, degree: int = DEFAULT_DEGREE,
           scheme: str = DEFAULT_SCHEME, newton_iter: int = NEWTON_ITER) -> tuple[Any, Any]:
    """``(Z, x_end)`` of one element of length ``h`` from ``x``: the predictor followed by
    ``newton_iter`` full Newton iterations on the collocation equations, as SX expressions of
    ``x``, ``u`` and whatever else ``f`` depends on."""
    n = x.shape[0]
    xs, Z = ca.SX.sym("xs", n), ca.SX.sym("Z", n * degree)
    G, x_end = equations(f, xs, u, h, degree, scheme, Z)
    Z_next = Z - ca.solve(ca.jacobian(G, Z), G)  # one full Newton iteration (as SX)
    Zk = predictor(f, x, u, h, degree, scheme)
    for _ in range(newton_iter):
        Zk = ca.substitute([Z_next], [Z, xs], [Zk, x])[0]
    return Zk, ca.substitute([x_end], [Z, xs], [Zk, x])[0]


def step(f: Callable[[Any, Any], Any], x: Any, u: Any, dt: float, substeps: int,
         degree: int = DEFAULT_DEGREE, scheme: str = DEFAULT_SCHEME,
         newton_iter: int = NEWTON_ITER) -> Any:
    """The drift part of one sampling interval: ``substeps`` collocation elements of length
    ``dt / substeps`` (:func:`newton`), as an SX expression."""
    xk = x
    for _ in range(substeps):
        xk = newton(f, xk, u, dt / substeps, degree, scheme, newton_iter)[1]
    return xk
