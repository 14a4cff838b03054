"""MPPI: model predictive path integral control (Williams et al. 2017, information-theoretic MPC).

One control step (``MPPI.step``), all samples as one batch:

1. estimate ``x_hat(k)`` with the configured estimator (``auto``: the true state where the
   plant measures it, an EKF otherwise; ``pf`` stands for a non-Gaussian-capable filter);
2. shift the nominal input sequence by one step (last input repeated);
3. sample K perturbed sequences ``V_k = clip(U_nom + eps_k)``, ``eps_k ~ N(0, diag(sigma^2))``
   per step and input (sample 0 is the nominal itself when ``include_nominal``);
4. roll all of them out from ``x_hat(k)`` in one call of the shared engine
   (:mod:`nmpcbench.compute.rollout`), cost ``J_k`` = tracking (Q) + input rate (R) + effort
   (S), with the unit-free weights of :mod:`nmpcbench.plugins.weights` (the same
   normalization as NMPC);
5. weights ``w_k = exp(-(J_k - min J) / lambda)``, ``U_nom = sum_k w_k V_k / sum_k w_k`` (a
   convex combination of clipped sequences, so it respects the input bounds);
6. apply ``U_nom[0]``.

Choices (documented, overridable): ``sigma`` is given as a fraction of each input's range
(default 0.1); the temperature is relative, ``lambda = temperature * (mean J - min J)``
(default 0.1), which makes one setting work across plants whose costs differ by orders of
magnitude (an absolute ``lambda`` is available as ``temperature_abs``); the MPPI control-cost
term ``lambda u' Sigma^-1 eps`` is omitted (as in most practical MPPI implementations, the
input-rate cost plays its part); the horizon defaults to the paper's Table 2 T_p on its problems
and to about two dominant time constants of the linearization elsewhere
(:func:`nmpcbench.controllers.linearization.default_horizon`); the nominal sequence starts at
``u0``. Options beyond the plain algorithm: ``correlation`` (AR(1)-correlated perturbations
along the horizon, smoother samples that search fewer effective dimensions), ``iterations``
(several sample-weight-update passes per step) and ``adapt`` (below); all off by default.

Plants the paper's tables do not cover (``feedback = "auto"``, the default, so that the defaults
work on a plant nobody tuned them for): the samples are corrections rolled out under an
ancillary LQR law (:mod:`nmpcbench.controllers.ancillary`: LQR's design at each set point,
Williams et al. 2018's MPPI with an ancillary controller), ``u = u_law(x) + U``, and one sample
of every batch (the last, ``law_sample``) is the law itself: the correction that reproduces LQR
at each step's set point. So the batch always holds the previous plan (sample 0), the law, and
K - 2 perturbations of the plan. Why: on an open-loop unstable or lightly damped plant the
weighted mean of open-loop samples moves slowly in the directions the cost barely sees and
carries sampling noise in the others, and no fixed ``sigma`` fixes both; under the law the
samples correct a loop that LQR already stabilizes near the set point. Where no LQR law exists
(no steady state reaches a set point, or the linearization is not stabilizable) ``auto`` falls
back to the plain algorithm and ``describe()["feedback_used"]`` says why; ``feedback = "lqr"``
then refuses to build. On the paper's problems ``auto`` keeps the plain algorithm (as LQR's
input-bound fit does), so their tables are unchanged. ``law_sample = None`` (default) means
"with the law"; ``True`` without the law makes the sample u_ss of each step's set point. The
plant's own stabilizer (``stabilizer = true``) takes precedence over the law. Cost: the law is
designed once at build (one steady-state solve and one ``dlqr`` per set point), and the rollout
evaluates it at every predicted step.

``adapt`` (off by default): ``sigma`` per horizon step and input follows the weighted spread
of the batch about its proposal, ``sigma <- (1 - adapt) sigma + adapt * spread``, bounded by
``sigma_bounds`` (fractions of the input range), the covariance adaptation of CEM-style MPPI.
It stays an option: it added nothing to the law, and alone it fell short of it.

What was measured for these choices (held-out seeds, the test-only plants of
``tests/plants_testonly.py``, the cost of the law per step) is in
``benchmarks/results/defaults_notes.md``; the old-against-new evaluation is
``benchmarks/defaults_sampling_adaptive.py``'s.

Constraints: the plant's state and output constraints (hard and soft alike) enter the cost
through the shared engine's constraint term, linear in each predicted violation
(``constraint_weight`` per constraint scale and step,
:func:`nmpcbench.plugins.weights.constraint_weights`; 0 ignores them): samples that leave
the constraints get exponentially small weights. Nothing guarantees that the weighted mean
keeps them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from nmpcbench.compute.codegen import EvalPath
from nmpcbench.compute.limits import check_horizon, rollout_bytes_per_instruction
from nmpcbench.compute.rollout import Rollout
from nmpcbench.controllers.ancillary import resolve_feedback
from nmpcbench.controllers.linearization import default_horizon
from nmpcbench.controllers.sampling import (
    effective_sample_size,
    full_shape,
    shift,
    softmin_weights,
    weighted_mean,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem, Step
from nmpcbench.core.model import Plant
from nmpcbench.core.objective import Objective, objective_entries, resolve
from nmpcbench.core.steady import SteadyInputs
from nmpcbench.plugins.estimating import Estimating
from nmpcbench.plugins.space import DeclaredSpace
from nmpcbench.plugins.validation import check_choices, in_range, integer, nonnegative, positive
from nmpcbench.plugins.weights import constraint_weights, per_component, physical_weights


class MPPI:
    """Model predictive path integral control on the shared batched rollout."""

    summary = "MPPI (Williams et al.): K sampled input sequences, exp(-J/lambda) weighted update"
    #: default search space of ``tune = "default"`` (temperature relative, sigma as a
    #: fraction of each input's range)
    tune_space: ClassVar[DeclaredSpace] = {"temperature": (0.01, 10.0), "sigma": (0.01, 0.5)}

    @dataclass(frozen=True)
    class Config:
        """samples K; horizon in steps (None: Table 2's T_p, or from the plant); sigma as a
        fraction of each input's range; temperature relative to the batch's mean - min cost (or
        ``temperature_abs`` in cost units); q, r, effort unit-free
        (nmpcbench.plugins.weights); constraint_weight: the cost of a predicted violation
        of one constraint scale per step; feedback: the ancillary LQR law ("auto": on plants
        without a paper row, where one exists); law_sample: one sample is the law (None: with
        the law); adapt: sigma follows the batch's weighted spread, within sigma_bounds
        (fractions of the input range)."""

        samples: int = 200
        horizon: int | None = None
        sigma: float | tuple[float, ...] = 0.1
        temperature: float = 0.1
        temperature_abs: float | None = None
        q: float | tuple[float, ...] = 1.0
        r: float | tuple[float, ...] = 1.0
        effort: float | tuple[float, ...] = 0.0
        include_nominal: bool = True
        correlation: float = 0.0  # AR(1) coefficient of the perturbations along the horizon
        iterations: int = 1  # sample-weight-update passes per control step
        stabilizer: bool = False
        feedback: Literal["auto", "lqr", "none"] = "auto"
        law_sample: bool | None = None
        constraint_weight: float = 1e3
        estimator: str = "auto"
        estimator_params: dict = field(default_factory=dict)
        eval_path: EvalPath = "auto"
        objective: str | dict | Objective | None = None  # instead of tracking (core.objective)
        adapt: float = 0.0
        sigma_bounds: tuple[float, float] = (0.003, 0.3)

        def __post_init__(self) -> None:
            integer("mppi", "samples", self.samples, "give the number of sampled sequences K "
                    "(a weighted average needs at least 2)", minimum=2)
            integer("mppi", "horizon", self.horizon, "give the prediction horizon in steps, or "
                    "leave it out for Table 2's T_p (or one from the plant)")
            nonnegative("mppi", "sigma", self.sigma, "give the perturbation std as a fraction "
                        "of each input's range (0.1 by default)")
            positive("mppi", "temperature", self.temperature, "give lambda relative to the "
                     "batch's mean - min cost (0.1 by default)")
            positive("mppi", "temperature_abs", self.temperature_abs, "give lambda in cost "
                     "units, or leave it out for the relative temperature")
            for key in ("q", "r", "effort"):
                nonnegative("mppi", key, getattr(self, key), "give a unit-free weight (a number "
                            "or one per component; see nmpcbench.plugins.weights)")
            in_range("mppi", "correlation", self.correlation, "give the AR(1) coefficient of "
                     "the perturbations along the horizon (0 = independent)", 0, 1,
                     hi_open=True)
            nonnegative("mppi", "constraint_weight", self.constraint_weight, "give the cost of "
                        "a predicted violation of one constraint scale per step (0 = ignore "
                        "the constraints)")
            integer("mppi", "iterations", self.iterations, "give the sample-weight-update "
                    "passes per control step")
            in_range("mppi", "adapt", self.adapt, "give the smoothing factor of the noise "
                     "adaptation (0 = a fixed sigma)", 0, 1)
            lo, hi = self.sigma_bounds
            positive("mppi", "sigma_bounds", lo, "give (lowest, highest) sigma of the "
                     "adaptation as fractions of the input range")
            if not hi >= lo:
                raise ConfigError(f"mppi: sigma_bounds = {list(self.sigma_bounds)} needs "
                                  "lowest <= highest; give (lowest, highest)")
            check_choices(self, "mppi", {"feedback": "'auto' uses an LQR law on plants "
                                         "without a paper row where one exists, 'lqr' "
                                         "always, 'none' never"})

    def __init__(self, config: Config | None = None) -> None:
        self.config = c = config or self.Config()
        self.estimating = Estimating("mppi", c.estimator, c.estimator_params)
        self.needs_true_state = False
        self.eval_path = "not built"
        self.objective: Objective | None = None  # resolved in build

    def describe(self) -> dict[str, Any]:
        out = asdict(self.config)
        out.update(objective_entries(self.config.objective, self.objective))
        out.update(horizon_used=getattr(self, "Tp", None), eval_path_used=self.eval_path,
                   feedback_used=getattr(self, "feedback_used", None),
                   law_sample_used=getattr(self, "law_sample", None),
                   **self.estimating.describe())
        if getattr(self, "law", None) is not None:
            out["feedback_law"] = self.law.describe()
        return out

    def build(self, problem: Problem) -> None:
        c, plant, model = self.config, problem.plant, problem.model
        if c.stabilizer and plant.stabilizer is None:
            raise ConfigError(f"mppi: plant {plant.name} ({plant.case}) has no stabilizer; "
                              "set stabilizer = false")
        self.Tp = default_horizon(problem) if c.horizon is None else c.horizon
        self.n_samples, self.problem, self.plant = c.samples, problem, plant
        check_horizon("mppi", "horizon", self.Tp, problem,
                      bytes_per_instruction=rollout_bytes_per_instruction(c.eval_path),
                      batch_floats_per_step=(3 * self.n_samples
                                             * (model.n + model.ny + 2 * model.nu)),
                      what="its batched rollout")
        self.sigma = per_component(c.sigma, model.nu, "mppi: sigma") * (plant.u_max - plant.u_min)
        Q, R, S = physical_weights(plant, c.q, c.r, c.effort, "mppi")
        self._build_feedback(problem)
        self.objective = resolve(plant, c.objective, "mppi")
        self.rollout = Rollout(model, self.Tp, self.n_samples, shared_x0=True, stabilizer=self.stab,
                               path=c.eval_path, objective=self.objective)
        ro = self.ro = self.rollout.bind()
        self.eval_path = ro.path
        ro.q_track[...], ro.r_rate[...], ro.r_effort[...] = Q, R, S
        ro.u_ref[...] = plant.u0
        if ro.q_con is not None:
            ro.q_con[...] = constraint_weights(plant, c.constraint_weight)
        self.estimating.build(problem)
        self.needs_true_state = self.estimating.needs_true_state
        self.lo, self.hi = plant.u_min, plant.u_max
        if self.stab is not None:  # the decision is a correction on top of u_st: range +- du
            du = plant.u_max - plant.u_min
            self.lo, self.hi = -du, du
        shape = (self.n_samples, self.Tp, model.nu)
        self._eps = np.empty(shape)  # the perturbations, drawn in place
        self._sigma, self._lo, self._hi = (full_shape(a, shape) for a in (self.sigma, self.lo,
                                                                           self.hi))
        du = plant.u_max - plant.u_min
        self._sig_lo, self._sig_hi = c.sigma_bounds[0] * du, c.sigma_bounds[1] * du
        self._build_law_sample(plant)
        self._lfilter = None
        if c.correlation > 0:  # here: scipy.signal takes ~1 s to import
            from scipy.signal import lfilter

            self._lfilter = lfilter

    def _build_feedback(self, problem: Problem) -> None:
        """What the samples are corrections to: the plant's stabilizer, the LQR law
        (``feedback``), or nothing (``stab`` None); ``feedback_used`` says which, and why."""
        c, plant = self.config, problem.plant
        self.stab = plant.stabilizer if c.stabilizer else None
        if c.stabilizer:
            self.law, self.feedback_used = None, "plant stabilizer"
            return
        self.law, self.feedback_used = resolve_feedback(c.feedback, problem, "mppi")
        if self.law is not None:
            self.stab = self.law.function

    def _build_law_sample(self, plant: Plant) -> None:
        """Whether the batch holds the law sample (``law_sample``), and its source without
        a law: the steady input of each set point."""
        c = self.config
        self.law_sample = self.law is not None if c.law_sample is None else c.law_sample
        if self.law_sample and self.law is None and self.stab is not None:
            raise ConfigError("mppi: law_sample = true with stabilizer = true: the samples are "
                              "corrections on top of the plant's stabilizer, which has no law "
                              "sample; set law_sample = false (or leave it out)")
        self._u_ss = None  # the law sample's source without feedback: u_ss of each set point
        if self.law_sample and self.law is None and self.stab is None:
            self._u_ss = SteadyInputs.of(plant)

    def reset(self, rng: np.random.Generator) -> None:
        plant = self.plant
        self.estimating.reset(rng)
        self.rng = rng
        self.u_applied = plant.u0.copy()
        self.u_dec = plant.u0 - (self._u_st(plant.x_hat0) if self.stab is not None else 0.0)
        self.plan = np.tile(self.u_dec, (self.Tp, 1))
        self.sig = np.tile(self.sigma, (self.Tp, 1))  # (Tp, s): adapted with ``adapt``
        self._sigma = full_shape(self.sig, self._eps.shape)

    def _law_sample(self, out: np.ndarray, r: np.ndarray) -> None:
        """The batch's law sample into ``out`` (Tp, s): with the LQR law, the correction that
        reproduces LQR at each step's set point; without, u_ss of each step's set point (left
        as the perturbed sample where u_ss is unknown)."""
        r = r.reshape(self.Tp, -1)
        if self.law is not None:
            np.clip(self.law.corrections(r), self._lo[-1], self._hi[-1], out=out)
        elif self._u_ss is not None:
            u = self._u_ss.along(r)
            if np.all(np.isfinite(u)):
                np.clip(u, self._lo[-1], self._hi[-1], out=out)

    def _u_st(self, x_hat: np.ndarray) -> np.ndarray:
        return np.asarray(self.stab(x_hat, self.u_applied)).ravel()

    def step(self, k: int, y: np.ndarray) -> Step:
        c, ro = self.config, self.ro
        x_hat = self.estimating.update(k, y, self.u_applied)           # 1. estimate
        nominal = shift(self.plan) if k > 0 else self.plan             # 2. shift
        ro.x0[...] = x_hat
        ro.u_prev[...] = self.u_dec
        ro.ua_prev[...] = self.u_applied
        ro.r[...] = self.problem.reference_window(k + 1, self.Tp, now=k)
        for _ in range(c.iterations):
            eps = self.rng.standard_normal(out=self._eps)
            if self._lfilter is not None:  # AR(1) along the horizon with unit marginal std:
                b, g = c.correlation, np.sqrt(1 - c.correlation**2)  # e(i) = b e(i-1) + g z(i)
                eps, _ = self._lfilter([g], [1, -b], eps, axis=1, zi=(1 - g) * eps[:, :1])
            eps *= self._sigma
            if c.include_nominal:
                eps[0] = 0.0
            np.clip(np.add(nominal, eps, out=ro.U), self._lo, self._hi, out=ro.U)  # 3. sample
            if self.law_sample:
                self._law_sample(ro.U[-1], ro.r)
            ro()                                                       # 4. roll out
            J = ro.J
            J_min = J.min()
            lam = c.temperature_abs or c.temperature * (float(J.mean() - J_min) + 1e-300)
            w = softmin_weights(J, lam, J_min)                         # 5. weight, update
            if c.adapt > 0:  # the weighted spread about the proposal, per step and input
                spread = np.sqrt(weighted_mean(w, (ro.U - nominal) ** 2))
                self.sig = np.clip((1 - c.adapt) * self.sig + c.adapt * spread,
                                   self._sig_lo, self._sig_hi)
                self._sigma = full_shape(self.sig, self._eps.shape)
            nominal = weighted_mean(w, ro.U)
        self.plan = nominal
        self.u_dec = self.plan[0].copy()                               # 6. apply
        u = self.u_dec + (self._u_st(x_hat) if self.stab is not None else 0.0)
        self.u_applied = np.clip(u, self.plant.u_min, self.plant.u_max)
        info = {"J_min": float(J_min), "ess": effective_sample_size(w)}
        if c.adapt > 0:  # the adapted sigma of the first step and input (input units)
            info["sigma"] = float(self.sig[0, 0])
        return Step(u=self.u_applied.copy(), x_hat=x_hat, info=info)
