"""Linear baselines from python-control: LQR on the plant linearized at its operating point;
with an estimator (``estimator = "ekf"``, the default where the state is not measured) it is
the LQG controller.

Design, at build, for every distinct set point of the reference schedule (a reset only
restarts the estimator):

1. operating point (x_ss, u_ss): the steady state with the controlled states at the set point
   (:func:`nmpcbench.controllers.linearization.operating_point`, shared with the ``steady``
   baseline);
2. linearization: the CasADi Jacobians of the continuous drift, ``A = df/dx``, ``B = df/du``
   -> ``control.ss(A, B, I, 0)`` -> ``control.c2d(sys, dt, method)`` (zero-order hold by
   default; ``linearization = "model"`` takes the Jacobians of the shared discrete model
   instead, i.e. the exact linearization of what the simulator integrates). The two can give
   very different gains: on the CSTR the Euler model has relative degree 2 from qc to C while
   the ZOH model has a tiny direct path that the near-cheap LQR (Q on C >> R) exploits
   (K_C = 193 vs -1058); both track; c2d is the default, the continuous-time design most LQR
   users start from;
3. gain: ``K = control.dlqr(Ad, Bd, Q, R)``, with Bryson-style normalized weights like the
   NMPC: ``Q_cc = q / e_c^2`` on the controlled states (e_c the success band), ``q_other /
   h_i^2`` on the others (h_i the plausible box's half-width), ``R = r / (u_max - u_min)^2``.

Control law: ``u = clip(u_ss - K (x_hat - x_ss), u_min, u_max)`` with the operating point of
the current set point. No integral action: the controller's model is the plant's, so there is
no steady-state offset to remove unless a study introduces mismatch.

Constraints: LQR does not see the plant's state and output constraints
(:mod:`nmpcbench.core.constraints`); it respects only the input bounds (clipping). Their
violations are measured like every controller's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, Literal

import casadi as ca
import control
import numpy as np

from nmpcbench.controllers.estimating import Estimating
from nmpcbench.controllers.linearization import operating_point
from nmpcbench.controllers.validation import nonnegative, one_of, positive
from nmpcbench.controllers.weights import physical_weights
from nmpcbench.core.errors import NmpcbenchError
from nmpcbench.core.interfaces import Problem, Step
from nmpcbench.core.model import DiscreteModel, Plant
from nmpcbench.plugins.space import DeclaredSpace

__all__ = ["LQR", "operating_point"]


class LQR:
    """Discrete LQR (python-control) about the operating point of each set point."""

    summary = "LQR/LQG on the linearized plant (python-control c2d + dlqr), EKF by default"
    #: default search space of ``tune = "default"`` (unit-free weights)
    tune_space: ClassVar[DeclaredSpace] = {"q": (0.01, 100.0), "r": (0.01, 100.0)}

    @dataclass(frozen=True)
    class Config:
        """Weights are unit-free (see module docstring)."""

        q: float | tuple[float, ...] = 1.0
        q_other: float = 1e-3
        r: float | tuple[float, ...] = 1.0
        linearization: Literal["c2d", "model"] = "c2d"
        c2d_method: Literal["zoh", "foh", "tustin", "euler", "backward_diff"] = "zoh"
        estimator: str = "auto"
        estimator_params: dict = field(default_factory=dict)

        def __post_init__(self) -> None:
            nonnegative("lqr", "q", self.q, "give the unit-free tracking weight (a number or "
                        "one per controlled state)")
            nonnegative("lqr", "q_other", self.q_other, "give the unit-free weight of the "
                        "other states")
            positive("lqr", "r", self.r, "give the unit-free input weight (dlqr needs R > 0; "
                     "a number or one per input)")
            one_of("lqr", "linearization", self.linearization, ("c2d", "model"))
            one_of("lqr", "c2d_method", self.c2d_method,
                   ("zoh", "foh", "tustin", "euler", "backward_diff"))

    def __init__(self, config: Config | None = None) -> None:
        self.config = c = config or self.Config()
        self.estimating = Estimating("lqr", c.estimator, c.estimator_params)
        self.needs_true_state = False
        self.designs: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _weights(self, plant: Plant) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        idx = list(plant.reference.indices)
        half = (plant.x_max - plant.x_min) / 2
        Q_c, R, _ = physical_weights(plant, c.q, c.r, 0.0, "lqr")
        qd = c.q_other / half**2
        qd[idx] = Q_c
        return np.diag(qd), np.diag(R)

    def design(self, model: DiscreteModel, r: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x_ss, u_ss, K) for set point ``r``."""
        plant, c = model.plant, self.config
        x_ss, u_ss = operating_point(plant, r, "lqr")
        if c.linearization == "c2d":
            x, u = ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.s)
            jac = ca.Function("lqr_jac", [x, u], [ca.jacobian(plant.f(x, u), x),
                                                  ca.jacobian(plant.f(x, u), u)])
            A, B = (np.asarray(M) for M in jac(x_ss, u_ss))
            sysd = control.c2d(control.ss(A, B, np.eye(plant.n), np.zeros((plant.n, plant.s))),
                               model.dt, method=c.c2d_method)
            Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
        else:
            Ad, Bd, _ = (np.asarray(M) for M in model.F_jac(x_ss, u_ss, np.zeros(model.nw)))
        Q, R = self._weights(plant)
        try:
            K, _, _ = control.dlqr(Ad, Bd, Q, R)
        except Exception as exc:  # python-control raises ValueError/LinAlgError variants
            raise NmpcbenchError(
                f"lqr: no stabilizing LQR gain for {plant.name} at x_ss = {x_ss.tolist()} "
                f"({exc}); the linearization may be unstabilizable there"
            ) from None
        return x_ss, u_ss, np.asarray(K)

    def build(self, problem: Problem) -> None:
        plant = problem.plant
        self.designs = {}
        for row in plant.reference.values:
            if tuple(row) not in self.designs:
                self.designs[tuple(row)] = self.design(problem.model, np.asarray(row))
        self.estimating.build(problem)
        self.needs_true_state = self.estimating.needs_true_state
        self.problem = problem
        self.u_min, self.u_max = plant.u_min, plant.u_max

    def reset(self, rng: np.random.Generator) -> None:
        self.estimating.reset(rng)
        self.u_prev = self.problem.plant.u0.copy()

    def describe(self) -> dict[str, Any]:
        out = asdict(self.config)
        out.update(self.estimating.describe())
        out["designs"] = [{"r": list(r), "x_ss": d[0].tolist(), "u_ss": d[1].tolist(),
                           "K": d[2].tolist()} for r, d in self.designs.items()]
        return out

    def step(self, k: int, y: np.ndarray) -> Step:
        x_hat = self.estimating.update(k, y, self.u_prev)
        x_ss, u_ss, K = self.designs[tuple(self.problem.reference_window(k, 1)[0])]
        u = np.clip(u_ss - K @ (x_hat - x_ss), self.u_min, self.u_max)
        self.u_prev = u
        return Step(u=u, x_hat=x_hat, info={})
