"""The closed loop: determinism, paired noise, divergence, bounds, true-state hand-off."""

import numpy as np
import pytest
from conftest import ConstantController

from nmpcbench.core.errors import NmpcbenchError
from nmpcbench.core.simulate import controller_rng, noise_realization, simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def test_same_seed_same_run_bit_for_bit(cstr):
    a = simulate(cstr, create_controller("pid"), seed=7)
    b = simulate(cstr, create_controller("pid"), seed=7)
    c = simulate(cstr, create_controller("pid"), seed=8)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u) and np.array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)


def test_every_controller_sees_the_same_noise(cstr):
    a = simulate(cstr, ConstantController([100.0]), seed=3)
    b = simulate(cstr, create_controller("pid"), seed=3)
    W, V = noise_realization(cstr, 3, a.n_steps)
    # measurement noise is y - h(x) for both, whatever the controller did
    assert np.allclose(a.y[:, 0] - a.x[:-1, 1], V[:, 0], atol=1e-9)
    assert np.allclose(b.y[:, 0] - b.x[:-1, 1], V[:, 0], atol=1e-9)
    # the noise of a longer run extends the shorter one's
    W2, V2 = noise_realization(cstr, 3, 2 * a.n_steps)
    assert np.array_equal(W2[: a.n_steps], W) and np.array_equal(V2[: a.n_steps], V)


def test_controller_stream_is_independent_of_plant_stream(cstr):
    """The controller's draws are controller_rng(seed) whatever the plant and its noise."""
    c1, c2 = ConstantController([100.0]), ConstantController([100.0])
    simulate(cstr, c1, seed=1)
    simulate(create_plant("cstr", "6.5min", noise="uniform", sigma_v=2.0), c2, seed=1)
    np.testing.assert_array_equal(c1.draws, controller_rng(1).standard_normal(3))
    np.testing.assert_array_equal(c1.draws, c2.draws)
    c3 = ConstantController([100.0])
    simulate(cstr, c3, seed=2)
    np.testing.assert_array_equal(c3.draws, controller_rng(2).standard_normal(3))


def test_divergence_is_recorded_not_raised(cart):
    # full force in one direction pushes the cart out of its plausible box
    run = simulate(cart, ConstantController([4.5]), seed=0, duration=40.0)
    assert run.status == "diverged" and run.diverged_at is not None
    assert "box" in run.message
    assert np.all(np.isnan(run.x[run.diverged_at + 1:]))
    from nmpcbench.core.metrics import evaluate

    assert np.isnan(evaluate(run)["ISE"])


def test_euler_blow_up_of_the_cstr_is_a_divergence():
    # very low cooling ignites the reactor: T runs away and explicit Euler at 0.05 min explodes
    plant = create_plant("cstr", "6.5min", u_min=[1.0])
    run = simulate(plant, ConstantController([1.0]), seed=0)
    assert run.status == "diverged"
    fine = create_plant("cstr", "6.5min", u_min=[1.0], true_substeps=50)
    run_fine = simulate(fine, ConstantController([1.0]), seed=0)
    assert run_fine.status == "ok" and run_fine.x[-1, 1] > 500  # hot branch, integrated finely


def test_inputs_are_clipped_to_bounds(cstr):
    run = simulate(cstr, ConstantController([500.0]), seed=0, duration=0.5)
    assert np.all(run.u == 120.0) and run.n_clipped == run.n_steps


def test_nan_input_from_a_controller_raises_clearly(cstr):
    with pytest.raises(NmpcbenchError, match="finite inputs"):
        simulate(cstr, ConstantController([np.nan]), seed=0, duration=0.2)


def test_true_state_is_handed_over_on_request(cstr):
    ctrl = ConstantController([103.0], needs_true_state=True)
    run = simulate(cstr, ctrl, seed=0, duration=0.5)
    assert np.allclose(np.array(ctrl.seen), run.x[:-1])


def test_step_times_and_lengths(quad1):
    run = simulate(quad1, create_controller("pid"), seed=0)
    K = run.n_steps
    assert K == 100 and run.x.shape == (K + 1, 6) and run.u.shape == (K, 3)
    assert np.all(run.step_time > 0)


def test_step_time_is_the_controllers_own_time(cstr):
    """A controller that takes 3 ms per step is timed at >= 3 ms per step, and the loop's own
    bookkeeping is not charged to it (the same controller without the wait: well below)."""
    import time

    def slowed(ctrl, wait):
        step = ctrl.step

        def slow_step(k, y):
            if wait:
                time.sleep(wait)
            return step(k, y)

        ctrl.step = slow_step
        return ctrl

    plant = cstr.with_overrides(duration=0.5)
    slow = simulate(plant, slowed(create_controller("hold"), 3e-3), seed=0)
    fast = simulate(plant, slowed(create_controller("hold"), 0.0), seed=0)
    assert np.all(slow.step_time >= 3e-3)
    assert np.median(fast.step_time) < 1e-3
