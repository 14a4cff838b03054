"""The closed loop's per-step bookkeeping on Python floats gives the numpy checks' answers:
the same states, measurements, inputs, clipping count and divergence step as a plain loop, and
the buffered constraint signals the same violations as a plain call."""

import numpy as np
import pytest
from conftest import ConstantController

from nmpcbench.core.constraints import violation
from nmpcbench.core.interfaces import Step
from nmpcbench.core.simulate import ClosedLoop, controller_rng, noise_realization
from nmpcbench.plugins.registry import create_controller, create_plant


def plain_run(loop, seed):
    """The loop body written with plain CasADi calls and numpy reductions."""
    plant, ctrl, K = loop.plant, loop.controller, loop.problem.n_steps
    W, V = noise_realization(plant, seed, K)
    ctrl.reset(controller_rng(seed))
    x = np.full((K + 1, plant.n), np.nan)
    x_hat, y = np.full((K, plant.n), np.nan), np.full((K, plant.ny), np.nan)
    u = np.full((K, plant.nu), np.nan)
    x[0], n_clipped, diverged_at = plant.x0, 0, None
    for k in range(K):
        y[k] = np.asarray(loop.model.H(x[k], V[k])).ravel()
        st = ctrl.step(k, x[k].copy() if ctrl.needs_true_state else y[k].copy())
        uk = np.asarray(st.u, dtype=float).reshape(-1)
        assert uk.size == plant.nu and np.isfinite(uk).all()
        clipped = np.minimum(np.maximum(uk, plant.u_min), plant.u_max)
        n_clipped += int((clipped != uk).any())
        u[k] = clipped
        if st.x_hat is not None:
            x_hat[k] = np.asarray(st.x_hat, dtype=float).reshape(-1)
        x[k + 1] = np.asarray(loop.true_model.F(x[k], clipped, W[k])).ravel()
        if not ((x[k + 1] >= plant.x_min).all() and (x[k + 1] <= plant.x_max).all()):
            diverged_at = k + 1
            break
    return x, x_hat, y, u, n_clipped, diverged_at


class Alternating:
    """Inside, then outside the bounds, every other step; an (n, 1) estimate."""

    needs_true_state = True

    def build(self, problem):
        self.plant = problem.plant

    def reset(self, rng):
        self.rng = rng

    def step(self, k, y):
        p = self.plant
        u = p.u_max + 1.0 if k % 3 == 0 else (p.u_min - 1.0 if k % 3 == 1 else p.u0)
        return Step(u=u.tolist(), x_hat=y.reshape(-1, 1) + self.rng.standard_normal((y.size, 1)))


@pytest.mark.parametrize(("name", "case", "kw", "make", "duration"), [
    ("cstr", "6.5min", {}, lambda p: create_controller("pid"), None),
    ("cstr", "6.5min", {}, lambda p: Alternating(), None),
    ("cstr", "6.5min", {"u_min": [1.0]}, lambda p: ConstantController([1.0]), None),  # runs away
    ("cart_spring", "16s", {}, lambda p: ConstantController([4.5]), 40.0),  # leaves the box
    ("quadrotor", "case2", {}, lambda p: Alternating(), None),
    ("quadrotor", "case2", {}, lambda p: ConstantController(p.u0, needs_true_state=True), None),
])
def test_run_matches_the_plain_loop(name, case, kw, make, duration):
    plant = create_plant(name, case, **kw)
    loop = ClosedLoop(plant, make(plant), duration=duration)
    for seed in (0, 5):
        run = loop.run(seed)
        x, x_hat, y, u, n_clipped, diverged_at = plain_run(loop, seed)
        for key, ref in (("x", x), ("x_hat", x_hat), ("y", y), ("u", u)):
            assert np.array_equal(getattr(run, key), ref, equal_nan=True), key
        assert run.n_clipped == n_clipped and run.diverged_at == diverged_at
        assert run.status == ("ok" if diverged_at is None else "diverged")
        assert np.array_equal(run.violation, violation(plant, run.x), equal_nan=True)
