"""What the controllers derive from the plant itself: steady states, the linearization, its time
scale, and the prediction horizon that follows from it.

The paper's tables (``controllers/data``) hold tuned parameters for the paper's problems only;
on any other plant the controllers start from what the plant declares, through these:

- :func:`operating_point` (:mod:`nmpcbench.core.steady`, re-exported here): the steady state
  (x_ss, u_ss) with the controlled states at a set point. Used by LQR (the point it linearizes
  about), the ``steady`` baseline (the input it applies) and the design rules below.
- :func:`design_point`: where a rule linearizes: the operating point of the first set point, or
  the initial state and input (x0, u0) when no steady state reaches it.
- :func:`linearize`: the continuous Jacobians ``A = df/dx``, ``B = df/du`` at a point.
- :func:`dominant_time_constant`: ``1 / min |Re lambda_i(A)|`` over the eigenvalues of A with a
  non-zero real part (the slowest stable mode, or the e-folding time of the slowest unstable
  one), in the plant's time unit; None when every eigenvalue has a zero real part (integrators,
  undamped oscillators), where the linearization gives no time scale.
- :func:`plant_horizon`: ``ceil(HORIZON_TIME_CONSTANTS * tau / dt)`` steps, clipped to
  ``[HORIZON_MIN_STEPS, HORIZON_MAX_STEPS]``, or ``HORIZON_FALLBACK_STEPS`` when tau is None:
  the prediction then spans about two dominant time constants, the time a well-tuned loop needs
  to settle. Where the linearization has an integrator (:func:`integrating`: an eigenvalue at
  0) the horizon is ``HORIZON_MAX_STEPS``: the other modes' time constants say nothing of how
  long the integrator's return takes (measured on the cart-pole, where the pendulum's gave too
  short a horizon: ``benchmarks/results/defaults_notes.md``).
- :func:`default_horizon`: Table 2's T_p where the paper has a row for the plant's problem,
  :func:`plant_horizon` elsewhere (NMPC, MPPI and PF-MPC use it for ``horizon = None``).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from nmpcbench.controllers.paper import has_paper_row, table2_horizon
from nmpcbench.core.errors import NmpcbenchError
from nmpcbench.core.interfaces import Problem
from nmpcbench.core.model import Plant
from nmpcbench.core.steady import operating_point

#: prediction horizon of the plant rule: this many dominant time constants ...
HORIZON_TIME_CONSTANTS = 2.0
#: ... in at least / at most this many steps
HORIZON_MIN_STEPS = 10
HORIZON_MAX_STEPS = 40
#: steps when the linearization has no time scale (all eigenvalues on the imaginary axis)
HORIZON_FALLBACK_STEPS = 10


def design_point(plant: Plant) -> tuple[np.ndarray, np.ndarray]:
    """The point a design rule linearizes at: the operating point of the first set point, or
    (x0, u0) where no steady state reaches it."""
    try:
        return operating_point(plant, np.asarray(plant.reference.values[0], dtype=float))
    except NmpcbenchError:
        return plant.x0.copy(), plant.u0.copy()


def linearize(plant: Plant, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous Jacobians ``(A = df/dx, B = df/du)`` of the plant's drift at (x, u)."""
    xs, us = ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.nu)
    fx = plant.f(xs, us)
    jac = ca.Function("f_jacobians", [xs, us], [ca.jacobian(fx, xs), ca.jacobian(fx, us)])
    A, B = (np.asarray(M, dtype=float) for M in jac(x, u))
    return A, B


def dominant_time_constant(A: np.ndarray) -> float | None:
    """``1 / min |Re lambda|`` over the eigenvalues of ``A`` off the imaginary axis (time
    unit of the plant), or None when there are none (a real part below 1e-9 |A| counts as
    zero)."""
    A = np.atleast_2d(A)
    lam = np.linalg.eigvals(A)
    re = np.abs(lam.real)
    re = re[re > 1e-9 * max(float(np.linalg.norm(A, 2)), 1e-300)]  # off the axis, not rounding
    return None if re.size == 0 else float(1.0 / np.min(re))


def integrating(plant: Plant) -> bool:
    """Whether the plant's linearization at its design point has an eigenvalue at 0 (an
    integrator: a mode without a time scale of its own), |lambda| <= 1e-9 |A|."""
    A = np.atleast_2d(linearize(plant, *design_point(plant))[0])
    lam = np.abs(np.linalg.eigvals(A))
    return bool(np.any(lam <= 1e-9 * max(float(np.linalg.norm(A, 2)), 1e-300)))


def plant_horizon(plant: Plant, dt: float) -> int:
    """Prediction horizon in steps from the plant's dominant time constant, the longest where
    the plant integrates (module docstring)."""
    if integrating(plant):
        return HORIZON_MAX_STEPS
    tau = dominant_time_constant(linearize(plant, *design_point(plant))[0])
    if tau is None or not math.isfinite(tau):
        return HORIZON_FALLBACK_STEPS
    steps = math.ceil(HORIZON_TIME_CONSTANTS * tau / dt - 1e-9)
    return int(min(max(steps, HORIZON_MIN_STEPS), HORIZON_MAX_STEPS))


def default_horizon(problem: Problem) -> int:
    """Table 2's T_p for the paper's problems, :func:`plant_horizon` elsewhere (steps)."""
    plant = problem.plant
    if has_paper_row(plant.problem_id):
        return table2_horizon(plant.problem_id)
    return plant_horizon(plant, problem.dt)
