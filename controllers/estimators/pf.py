"""Particle filter (sequential importance resampling; Gordon et al. 1993), batched over particles.

One update (``PF.update``):

1. propagate every particle through the model with a process-noise draw of the plant's own
   kind (Gaussian or uniform) and predict its measurement: **one** mapped CasADi call
   ``(x, u, w) -> (F(x, u, w), h(F(x, u, w)))`` over all ``n_particles`` particles (at k = 0
   only h);
2. weight by the measurement likelihood of the plant's measurement-noise kind
   (``likelihood = "plant"``): Gaussian ``exp(-|r / std_v|^2 / 2)``, or uniform: 1 inside the
   box ``|r_i| <= sqrt(3) std_v,i``, 0 outside; ``likelihood = "gaussian"`` forces the Gaussian
   form (a mismatched filter, for studies);
3. estimate: the weighted mean and covariance (``P``);
4. resample when the effective sample size ``1 / sum w^2`` drops below
   ``resample_threshold * n_particles``, with one of the resamplers of
   :mod:`nmpcbench.controllers.sampling` (systematic by default), then roughen
   (Gordon et al.'s jitter: normal noise of std
   ``roughening * (max - min) * n_particles^(-1/n)`` per state), which keeps the cloud alive
   on plants with (near-)zero process noise (the CSTR's sigma_w = 1e-6, the quadrotor's 0).
   Default roughening = 0.5 (Gordon et al. suggest 0.2): the smallest of 0.2, 0.5, 1 whose
   cloud stays consistent with the truth under uniform noise (the measurement:
   ``benchmarks/results/estimator_notes.md``).

Choices: the initial cloud is drawn from N(x_hat0, P0). If no particle is consistent with a
measurement (possible with the uniform likelihood), that step is weighted with the Gaussian
likelihood of the same std instead, and ``n_inconsistent`` counts such steps.

Construction in ``build`` (the batched propagation and measurement Functions, the likelihood's
constants, the buffers: ``update`` writes the particles, the input and the noise draws straight
into the Functions' inputs); ``reset`` draws the initial cloud. The weighted cloud is exposed as
:meth:`PF.cloud` (the :class:`~nmpcbench.core.interfaces.ParticleEstimator` protocol), which
PF-MPC samples its rollouts' initial states from.

Randomness: only the Generator passed to ``reset`` (the resamplers draw from it too).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.controllers.sampling import (
    RESAMPLERS,
    effective_sample_size,
    full_shape,
    normalized_weights,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem, WeightedCloud, check_measurement
from nmpcbench.core.noise import NoiseModel
from nmpcbench.plugins.validation import check_choices, in_range, integer, nonnegative


class PF:
    """Bootstrap particle filter with ESS resampling and roughening (see module docstring)."""

    summary = "particle filter (batched CasADi propagation, ESS resampling, Gaussian/uniform)"
    needs_true_state = False

    @dataclass(frozen=True)
    class Config:
        """n_particles: the number of particles. resample_threshold: resample when ESS < this
        fraction of n_particles. roughening: Gordon's jitter constant (0: off)."""

        n_particles: int = 500
        resample_threshold: float = 0.5
        resampler: Literal["systematic", "stratified", "residual", "multinomial"] = "systematic"
        roughening: float = 0.5
        likelihood: Literal["plant", "gaussian"] = "plant"

        def __post_init__(self) -> None:
            integer("pf", "n_particles", self.n_particles, "give the number of particles (a "
                    "weighted cloud needs at least 2; 500 by default)", minimum=2)
            in_range("pf", "resample_threshold", self.resample_threshold, "give the fraction "
                     "of N below which the effective sample size triggers resampling", 0, 1,
                     lo_open=True)
            nonnegative("pf", "roughening", self.roughening, "give Gordon's jitter constant "
                        "K (0 = off, 0.5 by default)")
            check_choices(self, "pf")

    def __init__(self, config: Config | None = None) -> None:
        self.config = config or self.Config()
        self.P: np.ndarray | None = None

    def build(self, problem: Problem) -> None:
        plant, model, c = problem.plant, problem.model, self.config
        n_particles, n, m = int(c.n_particles), model.n, model.ny
        std_v = np.asarray(plant.measurement_noise.std, float)
        if np.any(std_v <= 0):
            raise ConfigError(
                f"pf: plant {plant.name} ({plant.case}) has zero measurement noise on some "
                "output, so the likelihood is degenerate; use estimator 'true' for a "
                "noise-free full-state measurement"
            )
        x, u, w = ca.SX.sym("x", n), ca.SX.sym("u", model.nu), ca.SX.sym("w", model.nw)
        x_next = model.F(x, u, w)
        v0 = ca.DM.zeros(m)
        step = ca.Function("pf_propagate", [x, u, w], [x_next, model.H(x_next, v0)])
        # with p = n_particles: (X[n, p], u[s] shared, W[nw, p]) -> (X+[n, p], Y[m, p]), one
        # buffered call
        self._propagate = Buffered(step.map("pf_propagate_N", "serial", n_particles, [1], []))
        self._measure = Buffered(
            ca.Function("pf_measure", [x], [model.H(x, v0)]).map(n_particles))
        # the buffers in CasADi's shapes (numpy holds them as (p, n), (p, nw), (p, m)): the
        # particles (n, p), the input (s,), the noise draws (p, nw) written in place
        (X_in, u_in, self._W_in), (X_out, Y_out) = self._propagate.inputs, self._propagate.outputs
        self._X_in, self._u_in = X_in.T, u_in.reshape(-1)
        self._X_out, self._Y_prop = X_out.T, Y_out.T
        self._X_meas, self._Y_meas = self._measure.inputs[0].T, self._measure.outputs[0].T
        self._chol0 = np.linalg.cholesky(plant.P0 + 1e-12 * np.eye(n))
        self._x0, self._P0 = plant.x_hat0.copy(), plant.P0.copy()
        # per output and particle, in the residuals' layout (m, p), Fortran order as the view
        # of the (p, m) output buffer: elementwise at full speed, the same numbers
        self._inv_std, self._half_width = (
            np.asfortranarray(np.broadcast_to(a[:, None], (m, n_particles)))
            for a in (1.0 / std_v, np.sqrt(3.0) * std_v))
        self._uniform = c.likelihood == "plant" and plant.measurement_noise.kind == "uniform"
        self._noise = _NoiseDraws(plant.process_noise, self._W_in.shape)
        self._resample = RESAMPLERS[c.resampler]
        self._rough = c.roughening * n_particles ** (-1.0 / n)
        self._ess_min = c.resample_threshold * n_particles
        self._logw_equal = np.full(n_particles, -np.log(n_particles))
        self._logw_equal.flags.writeable = False  # shared by every resampled step: never mutated
        self._jitter = np.empty((n, n_particles))
        self.n_particles, self.n, self.m = n_particles, n, m

    def reset(self, rng: np.random.Generator) -> None:
        n_particles, n = self.n_particles, self.n
        self.X = self._x0[:, None] + self._chol0 @ rng.standard_normal((n, n_particles))
        self.logw = self._logw_equal
        self.rng = rng
        self.n_resampled = 0
        self.n_inconsistent = 0
        self.ess = float(n_particles)
        self.P = self._P0.copy()

    def cloud(self) -> WeightedCloud:
        """The particles (n_particles, n) and their normalized weights after the last update."""
        return WeightedCloud(self.X.T, normalized_weights(self.logw))

    def _loglik(self, r: np.ndarray) -> np.ndarray:
        gauss = -0.5 * np.add.reduce((r * self._inv_std) ** 2, axis=0)
        if not self._uniform:
            return gauss
        inside = np.logical_and.reduce(np.abs(r) <= self._half_width, axis=0)
        if not inside.any():  # no particle explains y: weight this step by the Gaussian form
            self.n_inconsistent += 1
            return gauss
        return np.where(inside, 0.0, -np.inf)

    def update(self, k: int, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        y = check_measurement(y, self.m, k, "PF")
        if k > 0:  # 1. propagate all particles and predict their measurements in one call
            self._X_in[...] = self.X
            self._u_in[...] = np.reshape(u_prev, self._u_in.shape)
            self._noise.draw(self.rng, self._W_in)
            self._propagate()
            self.X = self._X_out.copy()
            Y = self._Y_prop
        else:
            self._X_meas[...] = self.X
            self._measure()
            Y = self._Y_meas
        logw = self.logw + self._loglik(y[:, None] - Y)  # 2. weight
        w = normalized_weights(logw)
        x_hat = self.X @ w  # 3. estimate
        d = self.X - x_hat[:, None]
        self.P = (d * w) @ d.T
        self.ess = effective_sample_size(w)
        if self.ess < self._ess_min:  # 4. resample and roughen
            X = np.take(self.X, self._resample(self.rng, w), axis=1)
            if self._rough > 0:
                spread = np.maximum.reduce(X, axis=1) - np.minimum.reduce(X, axis=1)
                jitter = self.rng.standard_normal(out=self._jitter)
                X += np.multiply((self._rough * spread)[:, None], jitter, out=jitter)
            self.X = X
            self.logw = self._logw_equal
            self.n_resampled += 1
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        return x_hat


class _NoiseDraws:
    """``NoiseModel.sample(rng, rows)`` written into a preallocated (rows, dim) array: the same
    draws from ``rng`` and the same numbers, without a new array and the shape handling per call."""

    def __init__(self, noise: NoiseModel, shape: tuple[int, ...]) -> None:
        std = np.asarray(noise.std)
        self._gaussian = noise.kind == "gaussian"
        self._scale = full_shape(std if self._gaussian else np.sqrt(3.0) * std, shape)

    def draw(self, rng: np.random.Generator, out: np.ndarray) -> None:
        if self._gaussian:
            np.multiply(rng.standard_normal(out=out), self._scale, out=out)
        else:
            np.multiply(rng.uniform(-1.0, 1.0, out.shape), self._scale, out=out)
