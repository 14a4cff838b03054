"""The fast paths of the sampling pieces give the plain formulas' numbers, bit for bit, and
draw the same random numbers: shift, weighted mean, weighted index draws, full-shape operands,
in-place draws; and MPPI and PF-MPC steps against the plain code."""

import numpy as np
import pytest

from nmpcbench.controllers import sampling
from nmpcbench.controllers.mppi import MPPI
from nmpcbench.controllers.pfmpc import PFMPC
from nmpcbench.core.errors import NmpcbenchError
from nmpcbench.core.interfaces import Step
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_plant


def plain_shift(plan, axis=0):
    plan = np.moveaxis(plan, axis, 0)
    return np.moveaxis(np.concatenate([plan[1:], plan[-1:]], axis=0), 0, axis)


@pytest.mark.parametrize(("shape", "axis"), [((10, 2), 0), ((200, 10, 2), 1), ((5, 1), 0),
                                             ((1, 3), 0), ((7, 4, 3), -2), ((3, 1, 2), 1)])
def test_shift_matches_the_concatenation_also_in_place(shape, axis):
    plan = np.random.default_rng(0).standard_normal(shape)
    ref = plain_shift(plan, axis)
    assert np.array_equal(sampling.shift(plan, axis), ref)
    out = np.empty_like(plan)
    assert sampling.shift(plan, axis, out=out) is out and np.array_equal(out, ref)
    sampling.shift(plan, axis, out=plan)
    assert np.array_equal(plan, ref)


def test_weighted_mean_is_tensordot_bit_for_bit():
    rng = np.random.default_rng(1)
    for shape in [(200, 10, 2), (50, 3), (7, 1, 1)]:
        w = sampling.softmin_weights(rng.standard_normal(shape[0]) * 30, 1.0)
        batch = rng.standard_normal(shape)
        assert np.array_equal(sampling.weighted_mean(w, batch), np.tensordot(w, batch, axes=1))


def test_weighted_indices_are_the_generators_choice():
    rng = np.random.default_rng(2)
    for _ in range(300):
        N, size = int(rng.integers(2, 600)), int(rng.integers(1, 400))
        w = sampling.normalized_weights(rng.standard_normal(N) * rng.choice([0.1, 10, 300]))
        seed = int(rng.integers(2**31))
        a, b = np.random.default_rng(seed), np.random.default_rng(seed)
        assert np.array_equal(a.choice(N, size=size, p=w), sampling.weighted_indices(b, w, size))
        assert a.random() == b.random()  # the same draws consumed
    with pytest.raises(NmpcbenchError, match="NaN"):
        sampling.weighted_indices(rng, np.array([0.5, np.nan]), 3)


def test_softmin_with_a_given_minimum_is_the_same():
    J = np.random.default_rng(3).standard_normal(200) * 1e3
    assert np.array_equal(sampling.softmin_weights(J, 7.0, J.min()),
                          sampling.softmin_weights(J, 7.0))


def test_full_shape_operands_and_in_place_draws_change_no_number():
    rng = np.random.default_rng(4)
    for shape in [(200, 10, 1), (200, 5, 3), (500, 6)]:
        x, lo, hi = rng.standard_normal(shape), -0.5 * rng.random(shape[-1]), rng.random(shape[-1])
        full = [sampling.full_shape(a, shape) for a in (lo, hi)]
        assert not full[0].flags.writeable and full[0].flags.c_contiguous
        assert np.array_equal(np.clip(x, *full), np.clip(x, lo, hi))
        assert np.array_equal(x * full[1], x * hi)
        a, b = np.random.default_rng(5), np.random.default_rng(5)
        assert np.array_equal(a.standard_normal(shape), b.standard_normal(out=np.empty(shape)))
        assert a.random() == b.random()


class PlainMPPI(MPPI):
    """MPPI's step as first written (allocating numpy calls), the reference for the fast one."""

    def step(self, k, y):
        c, ro = self.config, self.ro
        x_hat = self.estimating.update(k, y, self.u_applied)
        nominal = plain_shift(self.plan) if k > 0 else self.plan
        ro.x0[...] = x_hat
        ro.u_prev[...] = self.u_dec
        ro.ua_prev[...] = self.u_applied
        ro.r[...] = self.problem.reference_window(k + 1, self.Tp)
        for _ in range(c.iterations):
            eps = self.rng.standard_normal((self.n_samples, self.Tp, nominal.shape[1]))
            if c.correlation > 0:
                from scipy.signal import lfilter

                b, g = c.correlation, np.sqrt(1 - c.correlation**2)
                eps, _ = lfilter([g], [1, -b], eps, axis=1, zi=(1 - g) * eps[:, :1])
            eps *= self.sigma
            if c.include_nominal:
                eps[0] = 0.0
            np.clip(nominal + eps, self.lo, self.hi, out=ro.U)
            ro()
            J = ro.J
            lam = c.temperature_abs or c.temperature * (float(J.mean() - J.min()) + 1e-300)
            w = np.exp(-(J - J.min()) / lam)
            w = w / w.sum()
            nominal = np.tensordot(w, ro.U, axes=1)
        self.plan = nominal
        self.u_dec = self.plan[0].copy()
        u = self.u_dec + (self._u_st(x_hat) if self.stab is not None else 0.0)
        self.u_applied = np.clip(u, self.plant.u_min, self.plant.u_max)
        return Step(u=self.u_applied.copy(), x_hat=x_hat,
                    info={"J_min": float(J.min()), "ess": sampling.effective_sample_size(w)})


class PlainPFMPC(PFMPC):
    """PF-MPC's step as first written, the reference for the fast one."""

    def step(self, k, y):
        c, ro = self.config, self.ro
        x_hat = self.estimating.update(k, y, self.u_applied)
        start = np.broadcast_to(self.plant.u0, self.U.shape) if k == 0 else plain_shift(
            self.U, axis=1)
        v = self.rng.standard_normal(self.U.shape) * self.sigma_v
        U = np.clip(start + np.cumsum(v, axis=1), self.plant.u_min, self.plant.u_max)
        if not c.carry_weights:
            self.logw[:] = -np.log(self.n_particles)
        if self.x0_mode == "mean":
            ro.x0[...] = x_hat
        else:
            cloud = self.cloud_of.cloud()
            ro.x0[...] = cloud.X[self.rng.choice(cloud.w.size, size=self.n_particles, p=cloud.w)]
        ro.U[...] = U
        ro.u_prev[...] = self.u_applied
        ro.ua_prev[...] = self.u_applied
        ro.r[...] = self.problem.reference_window(k + 1, self.Tp)
        ro()
        w = sampling.normalized_weights(self.logw - ro.J / (2 * c.tau))
        plan = np.tensordot(w, U, axes=1)
        self.u_applied = np.clip(plan[0], self.plant.u_min, self.plant.u_max)
        ess = sampling.effective_sample_size(w)
        if ess < c.resample_threshold * self.n_particles:
            ro.U[...] = U[sampling.systematic(self.rng, w)]
            self.logw[:] = -np.log(self.n_particles)
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        return Step(u=self.u_applied.copy(), x_hat=x_hat,
                    info={"ess": ess, "J_min": float(ro.J.min())})


CASES = [("cstr", "6.5min"), ("cart_spring", "16s"), ("quadrotor", "case2")]


@pytest.mark.parametrize(("name", "case"), CASES)
@pytest.mark.parametrize(("cls", "plain", "params"), [
    (MPPI, PlainMPPI, {}), (MPPI, PlainMPPI, {"estimator": "pf", "samples": 60}),
    (MPPI, PlainMPPI, {"correlation": 0.5, "iterations": 2, "samples": 40}),
    (PFMPC, PlainPFMPC, {"particles": 80}),
    (PFMPC, PlainPFMPC, {"particles": 50, "x0": "mean", "carry_weights": False}),
])
def test_fast_steps_match_the_plain_code_bit_for_bit(name, case, cls, plain, params):
    plant = create_plant(name, case)
    duration = min(plant.duration, 40 * plant.dt)
    fast = ClosedLoop(plant, cls(cls.Config(**params)), duration=duration).run(3)
    ref = ClosedLoop(plant, plain(plain.Config(**params)), duration=duration).run(3)
    for key in ("u", "x_hat", "x", "y"):
        assert np.array_equal(getattr(fast, key), getattr(ref, key), equal_nan=True), key
    assert fast.info == ref.info and fast.status == ref.status
