"""The particle filter's in-place update gives the plain formulas' numbers bit for bit and
draws the same random numbers, for every resampler and likelihood, Gaussian and uniform."""

import numpy as np
import pytest

from nmpcbench.controllers.estimators.pf import PF
from nmpcbench.controllers.sampling import effective_sample_size, normalized_weights
from nmpcbench.core.simulate import controller_rng, make_problem, noise_realization
from nmpcbench.plugins.registry import create_plant


class PlainPF(PF):
    """The update as first written (allocating numpy calls, the Buffered call form)."""

    def update(self, k, y, u_prev):
        if k > 0:
            W = self.plant.process_noise.sample(self.rng, self.n_particles).T
            X, Y = self._propagate.call(self.X, u_prev, W)
            self.X = X.copy()
        else:
            (Y,) = self._measure.call(self.X)
        Y = Y.reshape(self.m, self.n_particles)
        r = y[:, None] - Y
        std_v = np.asarray(self.plant.measurement_noise.std, float)
        loglik = -0.5 * np.sum((r * (1.0 / std_v)[:, None]) ** 2, axis=0)
        if self._uniform:
            inside = np.all(np.abs(r) <= (np.sqrt(3.0) * std_v)[:, None], axis=0)
            if inside.any():
                loglik = np.where(inside, 0.0, -np.inf)
            else:
                self.n_inconsistent += 1
        w = normalized_weights(self.logw + loglik)
        x_hat = self.X @ w
        d = self.X - x_hat[:, None]
        self.P = (d * w) @ d.T
        self.ess = effective_sample_size(w)
        if self.ess < self.config.resample_threshold * self.n_particles:
            self.X = self.X[:, self._resample(self.rng, w)]
            if self._rough > 0:
                spread = np.ptp(self.X, axis=1)
                self.X = self.X + (self._rough * spread)[:, None] * self.rng.standard_normal(
                    self.X.shape)
            self.logw = np.full(self.n_particles, -np.log(self.n_particles))
            self.n_resampled += 1
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        return x_hat


def measurements(plant, seed, n_steps):
    """y(k) = h(x(k)) + v(k) along the open-loop trajectory from x0 under u0 (plain calls)."""
    model = plant.discretize()
    W, V = noise_realization(plant, seed, n_steps)
    x, ys = plant.x0.copy(), []
    for k in range(n_steps):
        ys.append(np.asarray(model.H(x, V[k])).ravel())
        x = np.asarray(model.F(x, plant.u0, W[k])).ravel()
    return ys


@pytest.mark.parametrize(("name", "case", "kw"), [
    ("cstr", "6.5min", {}), ("cstr", "6.5min", {"noise": "uniform"}),
    ("cart_spring", "16s", {}), ("quadrotor", "case2", {}),
    ("quadrotor", "case2", {"noise": "uniform"})])
@pytest.mark.parametrize("params", [
    {}, {"resampler": "stratified", "likelihood": "gaussian"}, {"resampler": "residual"},
    {"resampler": "multinomial", "roughening": 0.0, "resample_threshold": 0.9}])
def test_update_matches_the_plain_code_bit_for_bit(name, case, kw, params):
    plant = create_plant(name, case, **kw)
    problem = make_problem(plant, duration=30 * plant.dt)
    fast, plain = PF(PF.Config(n_particles=120, **params)), PlainPF(PF.Config(n_particles=120,
                                                                             **params))
    for pf in (fast, plain):
        pf.build(problem)
        pf.reset(controller_rng(11))
    plain.plant = plant
    for k, y in enumerate(measurements(plant, 11, problem.n_steps)):
        a, b = fast.update(k, y, plant.u0), plain.update(k, y, plant.u0)
        assert np.array_equal(a, b) and np.array_equal(fast.P, plain.P), k
        assert fast.ess == plain.ess and np.array_equal(fast.X, plain.X), k
        ca, cb = fast.cloud(), plain.cloud()
        assert np.array_equal(ca.X, cb.X) and np.array_equal(ca.w, cb.w)
    assert (fast.n_resampled, fast.n_inconsistent) == (plain.n_resampled, plain.n_inconsistent)
    assert fast.rng.random() == plain.rng.random()  # the same draws consumed
