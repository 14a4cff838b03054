"""The fused loop's in-graph propagation against the numpy propagation: bit for bit."""

import numpy as np
import pytest

from nmpcbench.core.simulate import make_problem
from nmpcbench.plugins.registry import create_controller, create_plant

CONFIGS = [
    {"variant": "paper"},  # eq. 7, joint, prediction noise
    {"variant": "robust"},  # shift, carry_best, sequential, arrival cost
    {"variant": "minimal"},  # walk
    {"variant": "robust", "bounds": "resample"},
    {"variant": "paper", "bounds": "clip"},
    {"variant": "robust_blocked"},  # T_c < T_p
    {"variant": "robust", "estimator": "ekf"},  # control-only: no state propagation
]


def _built(plant, params, loop):
    c = create_controller("cacc", dict(params, inner_loop=loop, l_max=1))
    problem = make_problem(plant)
    c.build(problem)
    c.reset(np.random.default_rng(0))
    y = np.asarray(problem.model.H(plant.x0, np.zeros(plant.ny))).ravel()
    return c, (plant.x0 if c.needs_true_state else y)


@pytest.mark.parametrize("params", CONFIGS)
def test_fused_propagation_is_the_numpy_one_bit_for_bit(params):
    """From the same colony and state, step 1 with l_max = 1 (no sampling: the final colony is
    the propagated one) leaves the same colony in both loops."""
    plant = create_plant("cstr", "6.5min")
    ref, y = _built(plant, params, "numpy")
    fused, _ = _built(plant, params, "fused")
    ref.step(0, y)
    fused.loop.chi[...] = ref.loop.chi
    fused.loop.x_prior[...] = ref.loop.x_prior
    for name in ("u_dec", "u_applied", "x_hat", "carried"):
        setattr(fused, name, np.copy(getattr(ref, name)))
    ref.rng, fused.rng = np.random.default_rng(7), np.random.default_rng(7)
    ref.step(1, y)
    fused.step(1, y)
    assert np.array_equal(fused.loop.chi, ref.loop.chi)
    assert ref.rng.random() == fused.rng.random()  # the same draws were consumed
