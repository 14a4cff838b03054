"""Unscented Kalman filter on the shared discrete model, sigma points batched through it.

Sigma points: Van der Merwe's scaled set (filterpy's ``MerweScaledSigmaPoints``, 2n + 1 points;
``alpha``, ``beta``, ``kappa`` as options) and filterpy's ``unscented_transform`` for the
weighted means and covariances; the rest of the filter is the textbook algebra in numpy, on
whole arrays. One update:

1. predict (k > 0): sigma points of (x, P), all propagated by ``F(x, u(k-1), 0)`` in ONE
   buffered CasADi call, ``(x, P) = UT(sigmas_f) + Q``, then the sigma points redrawn around
   the prediction;
2. correct: the sigma points through ``h`` in ONE call, ``(z, S) = UT(sigmas_h) + R``, the
   cross covariance ``Pxz = sum_i Wc_i (sigma_f,i - x)(sigma_h,i - z)'``, the gain ``G = Pxz S^-1``,
   ``x += G (y - z)``, ``P -= G S G'`` (then symmetrized for the next Cholesky).

This is filterpy's ``UnscentedKalmanFilter.predict``/``update`` operation for operation (its
cross covariance summed over the sigma points in the same order), with its per-point Python
calls of ``fx``/``hx`` replaced by the batched model, so the numbers are the same.

Noise: the process noise is additive, ``x+ = F(x, u, 0) + G sqrt(dt) w``, so the predicted
covariance adds the discrete ``Q = G Sw G' dt`` (``model.Q``, Euler-Maruyama; see
:mod:`nmpcbench.core.model`); ``R = diag(std_v^2)``. Uniform noise of the same std has the same
covariances (the UKF, like the EKF, sees only second moments).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, unscented_transform

from nmpcbench.compute.codegen import Buffered
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem, check_measurement
from nmpcbench.plugins.validation import finite, nonnegative, positive


class UKF:
    """Unscented Kalman filter on the shared discrete model."""

    summary = "unscented Kalman filter, sigma points batched through the model in one call"
    needs_true_state = False

    @dataclass(frozen=True)
    class Config:
        """alpha, beta, kappa: Van der Merwe's sigma-point parameters. q_scale, r_scale,
        q_floor: as for the EKF (multiply Q and R; variance added to Q's diagonal, state
        units^2 per step)."""

        alpha: float = 0.5
        beta: float = 2.0
        kappa: float = 0.0
        q_scale: float = 1.0
        r_scale: float = 1.0
        q_floor: float = 0.0

        def __post_init__(self) -> None:
            positive("ukf", "alpha", self.alpha, "give the sigma points' spread (typically "
                     "1e-3 to 1)")
            nonnegative("ukf", "beta", self.beta, "give the prior-distribution term (2 for "
                        "Gaussian priors)")
            finite("ukf", "kappa", self.kappa, "give the secondary scaling (0 or 3 - n)")
            nonnegative("ukf", "q_scale", self.q_scale, "give a factor on the plant's process "
                        "noise covariance (1 = the true noise)")
            positive("ukf", "r_scale", self.r_scale, "give a factor on the plant's measurement "
                     "noise covariance (1 = the true noise)")
            nonnegative("ukf", "q_floor", self.q_floor, "give a variance in state units^2 per "
                        "step (0 = none)")

    def __init__(self, config: Config | None = None) -> None:
        self.config = config or self.Config()
        self.P: np.ndarray | None = None

    def build(self, problem: Problem) -> None:
        plant, model, c = problem.plant, problem.model, self.config
        n, m = model.n, model.ny
        if not n + c.kappa > 0:
            raise ConfigError(f"ukf: kappa = {c.kappa} must be > -n = {-n} for plant "
                              f"{plant.name} (the sigma points need n + kappa > 0); try 0")
        self.points = MerweScaledSigmaPoints(n, alpha=c.alpha, beta=c.beta, kappa=c.kappa)
        n_pts = self.points.num_sigmas()
        self.Wm, self.Wc = self.points.Wm, self.points.Wc
        # (x[n, pts], u[s] shared, w[nw, pts]) -> x_next[n, pts], one buffered call
        self._F_batch = Buffered(model.F.map("ukf_F", "serial", n_pts, [1], []))
        self._w0 = np.zeros((model.nw, n_pts))
        self._H_batch = Buffered(model.H_map(n_pts))
        self._v0 = np.zeros((m, n_pts))
        self.Q = model.Q * c.q_scale + np.eye(n) * c.q_floor
        self.R = model.R * c.r_scale
        self._x0, self._P0 = plant.x_hat0.astype(float).copy(), plant.P0.copy()
        self.m = m

    def reset(self, rng: np.random.Generator) -> None:
        self.x = self._x0.copy()
        self.P = self._P0.copy()

    def update(self, k: int, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        y = check_measurement(y, self.m, k, "UKF")
        points, Wm, Wc = self.points, self.Wm, self.Wc
        x, P = self.x, self.P
        if k > 0:  # 1. predict x(k|k-1), then redraw the sigma points around it
            sigmas = points.sigma_points(x, P)
            sigmas_f = self._F_batch.call(sigmas.T, u_prev, self._w0)[0].T.copy()
            x, P = unscented_transform(sigmas_f, Wm, Wc, self.Q)
        sigmas_f = points.sigma_points(x, P)
        # 2. correct with y(k)
        sigmas_h = self._H_batch.call(sigmas_f.T, self._v0)[0].T.copy()
        zp, S = unscented_transform(sigmas_h, Wm, Wc, self.R)
        SI = np.linalg.inv(S)
        dx, dz = sigmas_f - x, sigmas_h - zp
        # sum over the sigma points (axis 0) in their order, as filterpy's loop adds them
        Pxz = np.sum(Wc[:, None, None] * (dx[:, :, None] * dz[:, None, :]), axis=0)
        gain = np.dot(Pxz, SI)
        x = x + np.dot(gain, y - zp)
        P = P - np.dot(gain, np.dot(S, gain.T))
        self.P = 0.5 * (P + P.T)  # keep the covariance symmetric for the Cholesky
        self.x = x
        return np.asarray(x, dtype=float).ravel().copy()
