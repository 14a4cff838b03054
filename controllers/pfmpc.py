"""PF-MPC after Stahl and Hauth (2011): two particle filters, one for the state, one for the
future control sequence.

State filter: an estimator chosen by name (default ``auto``: the batched particle filter ``pf``,
or the true state where the plant measures it without noise, quadrotor case 1).

Control filter, one step (``PFMPC.step``), all particles as one batch:

1. time update: every control particle (a sequence of T_p inputs) is shifted by one step (last
   input repeated) and diffused as the random walk ``u(k) = u(k-1) + v(k-1)`` that the paper's
   eq. 7 takes from Stahl and Hauth: ``U(i) += sum_{l <= i} v(l)``, ``v ~ N(0, sigma_v^2)``,
   then clipped to the input bounds (at k = 0 the particles are that random walk from ``u0``);
2. "measurement" update with the reference as the measurement: each particle is rolled out by
   the shared engine (:mod:`nmpcbench.compute.rollout`) and weighted by
   ``w_i <- w_i exp(-J_i / (2 tau))``, ``J_i`` = tracking + input-rate cost with the unit-free
   weights of :mod:`nmpcbench.plugins.weights` (the same normalization as NMPC and MPPI: the
   reference acts as a measurement whose noise std is one success band);
3. estimate: the weighted mean sequence; apply its first input;
4. resample (systematic) when the effective sample size drops below
   ``resample_threshold * particles``.

Choices the source leaves open (documented, overridable):
- Initial states of the control rollouts (``x0``): ``"particles"`` (the ``auto`` default
  without the LQR law, when the state estimator exposes a weighted cloud, the
  :class:`~nmpcbench.core.interfaces.ParticleEstimator` protocol): control particle i is rolled
  out from a state particle drawn from the state filter's weighted cloud, so the weights
  estimate the *expected* cost over the state uncertainty; ``"mean"``: all from ``x_hat``.
- ``sigma_v`` is a fraction of each input's range per step (default 0.02); ``tau = 1``;
  ``particles = 200`` (the same sample budget as MPPI's K and CACC's N x l_max on the CSTR);
  horizon: the paper's Table 2 T_p on its problems, about two dominant time constants of the
  linearization elsewhere (:func:`nmpcbench.controllers.linearization.default_horizon`).
- Plants the paper's tables do not cover (``feedback = "auto"``, the default, so that the
  defaults work on a plant nobody tuned them for): as MPPI's (``controllers/mppi.py``), the
  particles are corrections rolled out under the ancillary LQR law of
  :mod:`nmpcbench.controllers.ancillary`, ``u = u_law(x_hat) + U``, one particle of every step
  (the last, ``law_particle``, with the mean prior weight) is the law itself, and the rollouts
  start from ``x_hat`` (``x0 = "auto"`` -> ``"mean"``; ``"particles"`` without the law): from
  the state particles, their spread through an unstable mode dominates the cost. Without the
  law, on an unstable plant, the control particles' weights collapsed onto one. Where no
  LQR law exists ``auto`` keeps the plain filter and ``describe()["feedback_used"]`` says why;
  on the paper's problems ``auto`` keeps it too, so their tables are unchanged. What was
  measured for these choices is in ``benchmarks/results/defaults_notes.md``; the
  old-against-new evaluation is ``benchmarks/defaults_sampling_adaptive.py``'s.
- Weights carry over between steps (sequential importance sampling); the shift changes what a
  particle means, so carrying them is a choice: ``carry_weights = False`` restarts from equal
  weights every step.

Constraints: the plant's state and output constraints (hard and soft alike) enter ``J_i``
through the shared engine's constraint term, linear in each predicted violation
(``constraint_weight`` per constraint scale and step, as in MPPI; 0 ignores them), so particles
that leave the constraints lose their weight. Nothing guarantees that the weighted mean keeps
them.

Cost per step: the state filter's update (one mapped call over its particles) plus one rollout
call over the control particles and a few numpy calls (diffusion, weights, resampling).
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
    normalized_weights,
    shift,
    systematic,
    weighted_indices,
    weighted_mean,
)
from nmpcbench.core.interfaces import ParticleEstimator, Problem, Step
from nmpcbench.core.objective import Objective, objective_entries, resolve
from nmpcbench.core.steady import SteadyInputs
from nmpcbench.plugins.estimating import Estimating
from nmpcbench.plugins.space import DeclaredSpace
from nmpcbench.plugins.validation import check_choices, in_range, integer, nonnegative, positive
from nmpcbench.plugins.weights import constraint_weights, per_component, physical_weights


class PFMPC:
    """Particle-filter MPC (Stahl and Hauth 2011) on the shared batched rollout."""

    summary = "PF-MPC (Stahl and Hauth 2011): particle filters over the state and the controls"
    #: default search space of ``tune = "default"`` (sigma_v as a fraction of each input's
    #: range per step; tau the likelihood temperature)
    tune_space: ClassVar[DeclaredSpace] = {"sigma_v": (0.002, 0.2), "tau": (0.1, 10.0)}

    @dataclass(frozen=True)
    class Config:
        """particles: control particles; horizon in steps (None: Table 2's T_p, or from the
        plant); sigma_v: the random-walk std as a fraction of each input's range per step; q, r
        unit-free (nmpcbench.plugins.weights); tau: likelihood temperature (1 = reference
        noise of one success band); constraint_weight: the cost of a predicted violation of one
        constraint scale per step; feedback: the ancillary LQR law ("auto": on plants without
        a paper row, where one exists); law_particle: one particle is the law (None: with the
        law); x0: the rollouts' initial states ("auto": x_hat with the law, the state
        particles without)."""

        particles: int = 200
        horizon: int | None = None
        sigma_v: float | tuple[float, ...] = 0.02
        q: float | tuple[float, ...] = 1.0
        r: float | tuple[float, ...] = 1.0
        tau: float = 1.0
        constraint_weight: float = 1e3
        resample_threshold: float = 0.5
        carry_weights: bool = True
        x0: Literal["auto", "particles", "mean"] = "auto"
        estimator: str = "auto"
        estimator_params: dict = field(default_factory=dict)
        eval_path: EvalPath = "auto"
        objective: str | dict | Objective | None = None  # instead of tracking (core.objective)
        feedback: Literal["auto", "lqr", "none"] = "auto"
        law_particle: bool | None = None

        def __post_init__(self) -> None:
            integer("pfmpc", "particles", self.particles, "give the number of control "
                    "particles (a weighted cloud needs at least 2)", minimum=2)
            integer("pfmpc", "horizon", self.horizon, "give the prediction horizon in steps, "
                    "or leave it out for Table 2's T_p (or one from the plant)")
            nonnegative("pfmpc", "sigma_v", self.sigma_v, "give the random-walk std as a "
                        "fraction of each input's range per step (0.02 by default)")
            for key in ("q", "r"):
                nonnegative("pfmpc", key, getattr(self, key), "give a unit-free weight (a "
                            "number or one per component; see nmpcbench.plugins.weights)")
            positive("pfmpc", "tau", self.tau, "give the likelihood temperature (1 = reference "
                     "noise of one success band)")
            nonnegative("pfmpc", "constraint_weight", self.constraint_weight, "give the cost "
                        "of a predicted violation of one constraint scale per step (0 = "
                        "ignore the constraints)")
            in_range("pfmpc", "resample_threshold", self.resample_threshold, "give the "
                     "fraction of N below which the effective sample size triggers "
                     "resampling", 0, 1)
            check_choices(self, "pfmpc")

    def __init__(self, config: Config | None = None) -> None:
        self.config = c = config or self.Config()
        self.estimating = Estimating("pfmpc", c.estimator, c.estimator_params, auto="pf")
        self.needs_true_state = False
        self.eval_path = "not built"
        self.objective: Objective | None = None  # resolved in build

    def describe(self) -> dict[str, Any]:
        out = asdict(self.config)
        out.update(objective_entries(self.config.objective, self.objective))
        out.update(horizon_used=getattr(self, "Tp", None), eval_path_used=self.eval_path,
                   x0_used=getattr(self, "x0_mode", None),
                   feedback_used=getattr(self, "feedback_used", None),
                   law_particle_used=getattr(self, "law_particle", None),
                   **self.estimating.describe())
        if getattr(self, "law", None) is not None:
            out["feedback_law"] = self.law.describe()
        return out

    def build(self, problem: Problem) -> None:
        c, plant, model = self.config, problem.plant, problem.model
        self.Tp = default_horizon(problem) if c.horizon is None else c.horizon
        self.n_particles, self.problem, self.plant = c.particles, problem, plant
        check_horizon("pfmpc", "horizon", self.Tp, problem,
                      bytes_per_instruction=rollout_bytes_per_instruction(c.eval_path),
                      batch_floats_per_step=4 * self.n_particles * (model.n + model.ny
                                                                    + 2 * model.nu),
                      what="its batched rollout")
        self.sigma_v = (per_component(c.sigma_v, model.nu, "pfmpc: sigma_v")
                        * (plant.u_max - plant.u_min))
        Q, R, _ = physical_weights(plant, c.q, c.r, 0.0, "pfmpc")
        self.estimating.build(problem)
        self.needs_true_state = self.estimating.needs_true_state
        est = self.estimating.estimator
        self.cloud_of = est if isinstance(est, ParticleEstimator) else None
        self.objective = resolve(plant, c.objective, "pfmpc")
        self.law, self.feedback_used = resolve_feedback(c.feedback, problem, "pfmpc")
        self.law_particle = (self.law is not None if c.law_particle is None
                             else c.law_particle)
        x0 = c.x0 if c.x0 != "auto" else ("mean" if self.law is not None else "particles")
        self.x0_mode = "particles" if x0 == "particles" and self.cloud_of else "mean"
        stab = self.law.function if self.law is not None else None
        self.rollout = Rollout(model, self.Tp, self.n_particles, shared_x0=self.x0_mode == "mean",
                               path=c.eval_path, objective=self.objective, stabilizer=stab)
        ro = self.ro = self.rollout.bind()
        self.eval_path = ro.path
        ro.q_track[...], ro.r_rate[...], ro.r_effort[...] = Q, R, 0.0
        if ro.q_con is not None:
            ro.q_con[...] = constraint_weights(plant, c.constraint_weight)
        self.U = ro.U  # the control particles live in the rollout's input (n_particles, Tp, s)
        self._v = np.empty_like(self.U)  # the random-walk steps, drawn in place
        self._start = np.empty_like(self.U)  # the shifted particles
        lo, hi = plant.u_min, plant.u_max
        if self.law is not None:  # the particles are corrections on top of the law: +- range
            lo, hi = plant.u_min - plant.u_max, plant.u_max - plant.u_min
        self._sigma_v, self._u_min, self._u_max = (
            full_shape(a, self.U.shape) for a in (self.sigma_v, lo, hi))
        self._u_ss = (SteadyInputs.of(plant) if self.law_particle and self.law is None
                      else None)

    def reset(self, rng: np.random.Generator) -> None:
        self.estimating.reset(rng)
        self.rng = rng
        self.logw = np.full(self.n_particles, -np.log(self.n_particles))
        self.u_applied = self.plant.u0.copy()
        self.u_dec = self.u_applied.copy()

    def _u_law(self, x_hat: np.ndarray) -> np.ndarray:
        """The feedback law's input at ``x_hat`` (0 without feedback)."""
        if self.law is None:
            return np.zeros_like(self.u_applied)
        return np.asarray(self.law.function(x_hat, self.u_applied)).ravel()

    def _law_particle(self, r: np.ndarray) -> None:
        """The last particle becomes the law's sequence (with the LQR law: the correction that
        reproduces LQR at each step's set point; without: u_ss of each step's set point, kept
        where u_ss is unknown), with the mean prior weight."""
        r = r.reshape(self.Tp, -1)
        if self.law is not None:
            seq = self.law.corrections(r)
        elif self._u_ss is not None:
            seq = self._u_ss.along(r)
            if not np.all(np.isfinite(seq)):
                return
        else:
            return
        np.clip(seq, self._u_min[-1], self._u_max[-1], out=self.U[-1])
        self.logw[-1] = -np.log(self.n_particles)

    def _diffuse(self, start: np.ndarray) -> None:
        """Random-walk time update of every particle (eqs. 7 and 10) and clipping."""
        v = np.multiply(self.rng.standard_normal(out=self._v), self._sigma_v, out=self._v)
        v = np.add(start, np.cumsum(v, axis=1, out=v), out=v)
        np.clip(v, self._u_min, self._u_max, out=self.U)

    def _state_particles(self, out: np.ndarray) -> None:
        """``n_particles`` initial states drawn from the state filter's weighted cloud into
        ``out`` (n_particles, n)."""
        cloud = self.cloud_of.cloud()
        np.take(cloud.X, weighted_indices(self.rng, cloud.w, self.n_particles), axis=0, out=out)

    def step(self, k: int, y: np.ndarray) -> Step:
        c, ro = self.config, self.ro
        x_hat = self.estimating.update(k, y, self.u_applied)             # state filter
        if k == 0:  # 1. time update; u0 as a decision: the correction on top of the law
            self.u_dec = self.plant.u0 - self._u_law(x_hat)
            self._diffuse(np.broadcast_to(self.u_dec, self.U.shape))
        else:
            self._diffuse(shift(self.U, axis=1, out=self._start))
        if not c.carry_weights:
            self.logw[:] = -np.log(self.n_particles)
        if self.x0_mode == "mean":                                       # 2. weight update
            ro.x0[...] = x_hat
        else:
            self._state_particles(out=ro.x0)
        ro.u_prev[...] = self.u_dec                                      # (ro.U is self.U)
        ro.ua_prev[...] = self.u_applied
        ro.r[...] = self.problem.reference_window(k + 1, self.Tp, now=k)
        if self.law_particle:
            self._law_particle(ro.r)
        ro()
        w = normalized_weights(self.logw - ro.J / (2 * c.tau))
        plan = weighted_mean(w, self.U)                                  # 3. estimate
        self.u_dec = plan[0].copy()
        self.u_applied = np.clip(self.u_dec + self._u_law(x_hat), self.plant.u_min,
                                 self.plant.u_max)
        ess = effective_sample_size(w)
        if ess < c.resample_threshold * self.n_particles:                # 4. resample
            self.U[...] = self.U[systematic(self.rng, w)]
            self.logw[:] = -np.log(self.n_particles)
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        return Step(u=self.u_applied.copy(), x_hat=x_hat,
                    info={"ess": ess, "J_min": float(ro.J.min())})
