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
   h_i^2`` on the others (h_i the plausible box's half-width), ``R = r / (u_max - u_min)^2``;
4. input-bound fit of R (``r_fit``; the default ``"auto"`` fits on plants the paper's tables
   do not cover when ``r`` is not given, ``"bounds"`` everywhere, ``"off"`` never): the
   weight r is doubled until the gain's answer to the deviation it will first meet stays
   within the input range, ``|K dx|_i <= u_max,i - u_min,i``, where dx is ``x_hat0 - x_ss``
   for the first set point and the previous set point's x_ss minus this one's for the others
   (the range, not the room from u_ss to the bound: with the room the fitted gain came out
   too slow to settle the test oscillator in its 12 s). A gain that asks for more than the
   bounds give saturates at once, and on a lightly damped plant the clipped linear law can
   limit-cycle (``tests/plants_testonly.py``'s oscillator, |u| <= 2: at r = 1, 98 % of the
   steps saturated and 0 of 5 held-out runs in the band; fitted, r x 512: 3 of 3,
   ``benchmarks/defaults_any_plant.py``). At most :data:`R_FIT_DOUBLINGS` doublings, fewer
   where dlqr fails on a larger r (the cart-pole swing-up, whose deviation of pi rad no linear
   gain fits: there the last gain found is kept); ``describe()["designs"]`` records
   the factor applied (``r_factor``) and whether the bound was met (``fits``).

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

from nmpcbench.controllers.linearization import operating_point
from nmpcbench.controllers.paper import has_paper_row
from nmpcbench.core.errors import NmpcbenchError
from nmpcbench.core.interfaces import Problem, Step
from nmpcbench.core.model import DiscreteModel, Plant
from nmpcbench.plugins.estimating import Estimating
from nmpcbench.plugins.space import DeclaredSpace
from nmpcbench.plugins.validation import check_choices, nonnegative, positive
from nmpcbench.plugins.weights import physical_weights

__all__ = ["LQR", "operating_point"]

#: at most this many doublings of r in the input-bound fit (a factor of about 1e12)
R_FIT_DOUBLINGS = 40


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
        r: float | tuple[float, ...] | None = None
        r_fit: Literal["auto", "bounds", "off"] = "auto"
        linearization: Literal["c2d", "model"] = "c2d"
        c2d_method: Literal["zoh", "foh", "tustin", "euler", "backward_diff"] = "zoh"
        estimator: str = "auto"
        estimator_params: dict = field(default_factory=dict)

        def __post_init__(self) -> None:
            nonnegative("lqr", "q", self.q, "give the unit-free tracking weight (a number or "
                        "one per controlled state)")
            nonnegative("lqr", "q_other", self.q_other, "give the unit-free weight of the "
                        "other states")
            if self.r is not None:
                positive("lqr", "r", self.r, "give the unit-free input weight (dlqr needs R > "
                         "0; a number or one per input), or leave it out for 1 fitted to the "
                         "input bounds")
            check_choices(self, "lqr", {
                "r_fit": "'auto' fits r to the input range on plants without a paper row when "
                         "r is not given, 'bounds' always, 'off' never"})

    def __init__(self, config: Config | None = None) -> None:
        self.config = c = config or self.Config()
        self.estimating = Estimating("lqr", c.estimator, c.estimator_params)
        self.needs_true_state = False
        self.designs: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.fits: dict[tuple, dict[str, Any]] = {}

    def _weights(self, plant: Plant) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        idx = list(plant.reference.indices)
        half = (plant.x_max - plant.x_min) / 2
        Q_c, R, _ = physical_weights(plant, c.q, 1.0 if c.r is None else c.r, 0.0, "lqr")
        qd = c.q_other / half**2
        qd[idx] = Q_c
        return np.diag(qd), np.diag(R)

    def fitting(self, plant: Plant) -> bool:
        """Whether R is fitted to the input bounds (``r_fit``, module docstring)."""
        c = self.config
        if c.r_fit == "auto":
            return c.r is None and not has_paper_row(plant.problem_id)
        return c.r_fit == "bounds"

    def design(self, model: DiscreteModel, r: np.ndarray,
               deviation: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """(x_ss, u_ss, K) for set point ``r``; with a ``deviation`` ``dx`` (state units) and
        the fit on (:meth:`fitting`), R is doubled until ``-K dx`` fits the input bounds."""
        plant, c = model.plant, self.config
        x_ss, u_ss = operating_point(plant, r, "lqr")
        if c.linearization == "c2d":
            x, u = ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.nu)
            jac = ca.Function("lqr_jac", [x, u], [ca.jacobian(plant.f(x, u), x),
                                                  ca.jacobian(plant.f(x, u), u)])
            A, B = (np.asarray(M) for M in jac(x_ss, u_ss))
            sysd = control.c2d(control.ss(A, B, np.eye(plant.n), np.zeros((plant.n, plant.nu))),
                               model.dt, method=c.c2d_method)
            Ad, Bd = np.asarray(sysd.A), np.asarray(sysd.B)
        else:
            Ad, Bd, _ = (np.asarray(M) for M in model.F_jac(x_ss, u_ss, np.zeros(model.nw)))
        Q, R = self._weights(plant)
        K = self._dlqr(Ad, Bd, Q, R, plant, x_ss)
        factor, fits = 1.0, True
        if deviation is not None and self.fitting(plant):
            fits = self._fits(K, deviation, plant)
            for _ in range(R_FIT_DOUBLINGS):
                if fits:
                    break
                try:  # a very large r can make the Riccati solve ill-conditioned
                    K_next = self._dlqr(Ad, Bd, Q, R * factor * 2.0, plant, x_ss)
                except NmpcbenchError:
                    break  # keep the last gain found, recorded as not fitting
                factor, K = factor * 2.0, K_next
                fits = self._fits(K, deviation, plant)
        self.fits[tuple(np.asarray(r, dtype=float).tolist())] = {"r_factor": factor,
                                                                   "fits": bool(fits)}
        return x_ss, u_ss, K

    @staticmethod
    def _dlqr(Ad: np.ndarray, Bd: np.ndarray, Q: np.ndarray, R: np.ndarray, plant: Plant,
              x_ss: np.ndarray) -> np.ndarray:
        try:
            K, _, _ = control.dlqr(Ad, Bd, Q, R)
        except Exception as exc:  # python-control raises ValueError/LinAlgError variants
            raise NmpcbenchError(
                f"lqr: no stabilizing LQR gain for {plant.name} at x_ss = {x_ss.tolist()} "
                f"({exc}); the linearization may be unstabilizable there"
            ) from None
        return np.asarray(K)

    @staticmethod
    def _fits(K: np.ndarray, dx: np.ndarray, plant: Plant) -> bool:
        """``|K dx|_i <= u_max,i - u_min,i`` on every input (module docstring, step 4)."""
        return bool(np.all(np.abs(K @ dx) <= (plant.u_max - plant.u_min) * (1 + 1e-9)))

    def build(self, problem: Problem) -> None:
        plant = problem.plant
        self.designs, self.fits = {}, {}
        x_from = np.asarray(plant.x_hat0, dtype=float)  # the deviation each design first meets
        for row in plant.reference.values:
            if tuple(row) not in self.designs:
                x_ss = operating_point(plant, np.asarray(row), "lqr")[0]
                self.designs[tuple(row)] = self.design(problem.model, np.asarray(row),
                                                       x_from - x_ss)
            x_from = self.designs[tuple(row)][0]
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
        out["r_fit_used"] = self.fitting(self.problem.plant) if self.designs else None
        out["designs"] = [{"r": list(r), "x_ss": d[0].tolist(), "u_ss": d[1].tolist(),
                           "K": d[2].tolist(),
                           **self.fits.get(tuple(float(v) for v in r), {})}
                          for r, d in self.designs.items()]
        return out

    def step(self, k: int, y: np.ndarray) -> Step:
        x_hat = self.estimating.update(k, y, self.u_prev)
        x_ss, u_ss, K = self.designs[tuple(self.problem.reference_window(k, 1)[0])]
        u = np.clip(u_ss - K @ (x_hat - x_ss), self.u_min, self.u_max)
        self.u_prev = u
        return Step(u=u, x_hat=x_hat, info={})
