"""PID design from the plant, and the linearized closed loop of the discrete PID.

**Gains from the plant** (``gains = "rule"``, and the default on plants the paper's tables do
not cover): pole placement per loop on a low-order fit of the linearization at
:func:`~nmpcbench.controllers.linearization.design_point`. Loop i (input i -> controlled state
c_i) has the Markov parameters ``h_k = e_c' A^k b_i`` of its transfer function; its relative
degree rho is the first k with ``h_k != 0``, and the fit matches the first Markov parameters:

- rho = 1: ``G(s) = b / (s + a)`` with ``b = h_0``, ``a = -h_1 / h_0``; a PI places both
  closed-loop poles at ``-w``: ``Kp = (2 w - a) / b``, ``Ki = w^2 / b``, ``Kd = 0``;
- rho = 2: ``G(s) = b / (s^2 + a1 s + a0)`` with ``b = h_1``, ``a1 = -h_2 / h_1``,
  ``a0 = a1^2 - h_3 / h_1``; a PID places all three poles at ``-w``: ``Kd = (3 w - a1) / b``,
  ``Kp = (3 w^2 - a0) / b``, ``Ki = w^3 / b`` (the characteristic polynomial is the same with
  the derivative on the measurement, on the error or on the rate state);
- rho >= 3 (or no path from the input): a PID cannot place the poles; set the gains.

The fit is exact where the loop is of order rho (the tank, a pendulum) and matches the loop's
response over the first samples otherwise. The closed-loop rate is
``w = clip(RULE_SPEEDUP * w_p, RULE_MIN_RATE / dt, RULE_MAX_RATE / dt)`` with the open loop's
natural rate ``w_p = |a|`` (rho = 1) or ``sqrt(|a0|)`` (rho = 2): twice as fast as the plant,
no slower than a time constant of 10 samples and no faster than one of 5 (faster, the one-sample
lag of a backward-difference derivative destabilizes the loop: on the test pendulum the
spectral radius passes 1 at w dt ~ 0.25).

**Saturation.** The rate is then lowered, where needed, until the proportional answer to the
initial error stays within the input range: ``|Kp(w) e_0| <= u_max,i - u_min,i`` with ``e_0 =
r_0 - x_hat0[c_i]`` (the first set point against the initial estimate), i.e. ``w <= (a + d) / 2``
(rho = 1) or ``w <= sqrt((a0 + d) / 3)`` (rho = 2) with ``d = |b| (u_max,i - u_min,i) / |e_0|``;
but never below ``RULE_MIN_RATE / dt`` (a time constant of 10 samples; where the bound asks for
less, the loop saturates at first and the anti-windup carries it). A loop faster than its
input can follow is a bang-bang loop with a linear design's overshoot: on the test oscillator
(``tests/plants_testonly.py``, |u| <= 2, e_0 = 1.2 m) the rule's w = 2 /s gives Kp = 8, a
first demand of 9.6 against a range of 4, and the input saturated in 21 % of the steps; limited,
w = 1.56 /s and Kp = 3.33. ``rule_gains(..., details)`` records the rate per loop and whether
the range limited it (``PID.describe()["rule"]``). The anti-windup (``anti_windup = "clamp"``,
:class:`~nmpcbench.controllers.pid.PID`) freezes the integral while the output saturates in the
error's direction. The gains are then checked
on the linearized discrete closed loop (the shared model's Jacobians, the configured discrete
form, all loops together): a spectral radius >= 1 is an error that names kp, ki and kd.

**The closed loop of the discrete PID** (:func:`closed_loop_matrix`), with the state fed back
exactly (no estimator) and deviations from the operating point: the loop state
``z_k = (x_k, I_{k-1}, c_{k-1}, d_{k-1})`` (plant state, integral, previous controlled value,
filtered derivative) maps to ``z_{k+1} = M z_k`` with

    e_k = -c_k,  c_k = C x_k
    raw_k = -(c_k - c_{k-1}) / dt  (derivative "measurement" or "error": the same in
            deviations),  or  -x_rate,k  (derivative "rate": the measured derivative)
    d_k = d_{k-1} + alpha (raw_k - d_{k-1}),  alpha = dt / (tau_d + dt)  (1 when unfiltered)
    I_k = I_{k-1} + Ki e_k dt
    u_k = Kp e_k + I_k + Kd d_k    (integral "backward": the current error included)
       or Kp e_k + I_{k-1} + Kd d_k (integral "forward": the forward rectangle)
    x_{k+1} = Ad x_k + Bd u_k.

Its eigenvalues decide whether a set of gains is stable in a given discrete form.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from nmpcbench.controllers.linearization import design_point, linearize
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import DiscreteModel, Plant

#: closed-loop rate of the rule: this many times the open loop's natural rate ...
RULE_SPEEDUP = 2.0
#: ... and at least / at most this many per sampling time (time constants of 10 and 5 samples)
RULE_MIN_RATE = 0.1
RULE_MAX_RATE = 0.2


def rate_states(plant: Plant, why: str = "derivative = 'rate'",
                fix: str = "use derivative = 'measurement'") -> list[int]:
    """For each controlled state c, the state j with ``dx_c/dt = x_j`` exactly (the cart's
    velocity, the quadrotor's rates), or a :class:`ConfigError` naming the loop, ``why`` it
    is needed and the ``fix``."""
    x, u = ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.nu)
    fx = plant.f(x, u)
    out = []
    for c in plant.reference.indices:
        jx = ca.jacobian(fx[c], x)
        ju = ca.jacobian(fx[c], u)
        ok = jx.is_constant() and ju.is_constant() and ju.nnz() == 0
        row = np.asarray(ca.DM(jx)).ravel() if ok else np.zeros(plant.n)
        nz = np.flatnonzero(row)
        at0 = float(ca.Function("f_c", [x, u], [fx[c]])(np.zeros(plant.n), np.zeros(plant.nu)))
        if not (ok and nz.size == 1 and row[nz[0]] == 1.0 and at0 == 0.0):
            raise ConfigError(
                f"pid: {why} needs the derivative of each controlled state to be a state "
                f"(dx/dt = x_j), but d{plant.states[c].name}/dt of plant {plant.name} is not; "
                f"{fix}")
        out.append(int(nz[0]))
    return out


def input_gains_on_rates(plant: Plant) -> np.ndarray:
    """Per loop i, ``d(dx_rate/dt)/du_i`` at the design point: 1 / inertia (or 1 / mass) where
    the controlled state's derivative is a state driven by input i (:func:`rate_states`)."""
    rates = rate_states(plant, "gains = 'paper_scaled'", "use gains = 'paper' with gain_scale")
    _, B = linearize(plant, *design_point(plant))
    return np.array([B[j, i] for i, j in enumerate(rates)])


def _markov(A: np.ndarray, B: np.ndarray, c: int, i: int, count: int) -> np.ndarray:
    h, v = [], B[:, i].copy()
    for _ in range(count):
        h.append(v[c])
        v = A @ v
    return np.array(h)


def rule_gains(plant: Plant, dt: float, details: list[dict] | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Kp, Ki, Kd) per loop by the pole-placement rule of the module docstring; ``details``,
    when given, receives per loop the rate w (1/time unit) and whether the input range
    limited it."""
    A, B = linearize(plant, *design_point(plant))
    kp, ki, kd = (np.zeros(plant.nu) for _ in range(3))
    r0 = np.asarray(plant.reference.values[0], dtype=float)
    for i, c in enumerate(plant.reference.indices):
        e0 = abs(float(r0[i] - plant.x_hat0[c]))
        span = float(plant.u_max[i] - plant.u_min[i])
        h = _markov(A, B, c, i, 4)
        weighted = np.abs(h) * dt ** np.arange(4)  # h_k dt^k: comparable across k
        big = weighted > 1e-9 * max(float(weighted.max()), 1e-300)
        rho = int(np.argmax(big)) + 1 if big.any() and float(weighted.max()) > 0 else 0
        name = f"{plant.states[c].name} by {plant.inputs[i].name}"
        if rho not in (1, 2):
            what = "does not move" if rho == 0 else f"has relative degree {rho} (> 2)"
            raise ConfigError(
                f"pid: cannot derive gains for plant {plant.name}: loop {i} ({name}) {what} "
                "in the linearization at the operating point, so a PID cannot place its "
                "poles; set kp, ki and kd in the controller's parameters")
        if rho == 1:
            b, a = h[0], -h[1] / h[0]
            w = _rate(abs(a), dt)
            d = abs(b) * span / e0 if e0 > 0 else np.inf
            w_sat = (a + d) / 2
        else:
            b = h[1]
            a1 = -h[2] / b
            a0 = a1**2 - h[3] / b
            w = _rate(np.sqrt(abs(a0)), dt)
            d = abs(b) * span / e0 if e0 > 0 else np.inf
            w_sat = np.sqrt(max(a0 + d, 0.0) / 3)
        limited = bool(w_sat < w)
        w = float(max(min(w, w_sat), RULE_MIN_RATE / dt)) if limited else w
        if rho == 1:
            kp[i], ki[i], kd[i] = (2 * w - a) / b, w**2 / b, 0.0
        else:
            kp[i], ki[i], kd[i] = (3 * w**2 - a0) / b, w**3 / b, (3 * w - a1) / b
        if details is not None:
            details.append({"loop": name, "rate": w, "limited_by_input_range": limited,
                            "initial_error": e0})
    return kp, ki, kd


def _rate(w_p: float, dt: float) -> float:
    return float(np.clip(RULE_SPEEDUP * w_p, RULE_MIN_RATE / dt, RULE_MAX_RATE / dt))


def closed_loop_matrix(model: DiscreteModel, x: np.ndarray, u: np.ndarray, kp: np.ndarray,
                       ki: np.ndarray, kd: np.ndarray, *, derivative: str = "measurement",
                       integral: str = "backward", tau_d: float = 0.0,
                       rates: list[int] | None = None) -> np.ndarray:
    """The matrix M of the linearized closed loop ``z_{k+1} = M z_k`` (module docstring) of
    the discrete model about (x, u); ``rates`` are the rate states for ``derivative =
    "rate"`` (:func:`rate_states`)."""
    n, s = model.n, model.nu
    Ad, Bd, _ = (np.asarray(M, dtype=float) for M in model.F_jac(x, u, np.zeros(model.nw)))
    idx = list(model.plant.reference.indices)
    C = np.eye(n)[idx]  # (s, n)
    dt = model.dt
    alpha = 1.0 if tau_d == 0 else dt / (tau_d + dt)
    Kp, Ki, Kd = np.diag(kp), np.diag(ki), np.diag(kd)
    Z = np.zeros((s, s))
    I_s = np.eye(s)
    # blocks acting on z = (x, I_prev, c_prev, d_prev)
    e = np.hstack([-C, Z, Z, Z])
    if derivative == "rate":
        if rates is None:
            raise ValueError("closed_loop_matrix: derivative = 'rate' needs rates")
        raw = np.hstack([-np.eye(n)[rates], Z, Z, Z])
    else:
        raw = np.hstack([-C / dt, Z, I_s / dt, Z])
    d_prev = np.hstack([np.zeros((s, n)), Z, Z, I_s])
    d = d_prev + alpha * (raw - d_prev)
    i_prev = np.hstack([np.zeros((s, n)), I_s, Z, Z])
    i_new = i_prev + Ki @ e * dt
    u_lin = Kp @ e + (i_new if integral == "backward" else i_prev) + Kd @ d
    x_next = np.hstack([Ad, np.zeros((n, 3 * s))]) + Bd @ u_lin
    c_now = np.hstack([C, Z, Z, Z])
    return np.vstack([x_next, i_new, c_now, d])


def spectral_radius(M: np.ndarray) -> float:
    """max |lambda(M)|."""
    return float(np.max(np.abs(np.linalg.eigvals(M))))
