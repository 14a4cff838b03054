import os

import numpy as np
import pytest

from nmpcbench.plugins.registry import create_plant


@pytest.fixture(scope="session", autouse=True)
def _compiled_code_cache(tmp_path_factory):
    """Compiled libraries go to a folder of this test session (never the user's cache):
    ``NMPCBENCH_TEST_CACHE_DIR`` names one to reuse between sessions. Set in os.environ, so
    the workers and command lines the tests start use it too."""
    folder = os.environ.get("NMPCBENCH_TEST_CACHE_DIR") or str(
        tmp_path_factory.mktemp("compiled"))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NMPCBENCH_CACHE_DIR", folder)
        yield folder


@pytest.fixture(scope="session")
def cstr():
    return create_plant("cstr", "6.5min")


@pytest.fixture(scope="session")
def cart():
    return create_plant("cart_spring", "6s")


@pytest.fixture(scope="session")
def quad1():
    return create_plant("quadrotor", "case1")


@pytest.fixture(scope="session")
def quad2():
    return create_plant("quadrotor", "case2")


class ConstantController:
    """Applies a fixed input; records what it was handed."""

    def __init__(self, u, needs_true_state=False):
        self.u = np.asarray(u, dtype=float)
        self.needs_true_state = needs_true_state
        self.seen = []

    def build(self, problem):
        self.n = problem.model.n

    def reset(self, rng):
        self.seen = []
        self.draws = rng.standard_normal(3)

    def step(self, k, y):
        from nmpcbench.core.interfaces import Step

        self.seen.append(np.array(y))
        return Step(u=self.u, x_hat=np.full(self.u.size and len(y), np.nan), info={})
