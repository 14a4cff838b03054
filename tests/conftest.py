import os

#: one BLAS thread in the test process (unless the environment sets it), set before numpy is
#: imported, as the study workers get (``nmpcbench.study.workers``): the tests' matrices are
#: far too small to gain from a pool, whose threads wait spinning after each call and take
#: the cores from the workers and compilers the tests start (on a loaded machine a 4 x 4
#: ``solve_triangular`` took 1.5 ms with the pool, 0.04 ms without)
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from nmpcbench.plugins.registry import create_plant  # noqa: E402

#: ``NMPCBENCH_EVAL_PATH`` as the session started: when set (``auto``, ``compiled``,
#: ``interpreted``), every test uses it, e.g. ``NMPCBENCH_EVAL_PATH=auto pytest`` compiles
#: wherever the code would outside the tests.
SESSION_EVAL_PATH = os.environ.get("NMPCBENCH_EVAL_PATH")

#: test modules whose subject is compiled code or the difference the evaluation path makes,
#: marked ``compiled`` here (other tests may carry the marker themselves)
COMPILED_MODULES = {
    # measures how far results move between the compiled and the interpreted path
    "test_baseline.py",
    # code generation itself: "auto" compiles, falls back, caches
    "test_rollout.py",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in COMPILED_MODULES:
            item.add_marker(pytest.mark.compiled)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Where a test (its fixtures included, and the workers and command lines it starts) asks
    for the ``"auto"`` evaluation path it gets the interpreted one: no test waits for gcc to
    build code it does not test. Tests marked ``compiled`` or ``slow`` keep ``"auto"``
    (compiled where a C compiler works; the slow tier's long runs repay the compiler and run as
    users run), but not those marked ``interpreted`` (slow tests of one or two runs per cell,
    whose code would run shorter than gcc takes to build it); an explicit ``"compiled"`` or
    ``"interpreted"`` is always kept (:func:`nmpcbench.compute.codegen.compile_function`). Set
    before the test's fixtures are built, so a fixture of a wider scope gets the path of the
    first test that needs it."""
    if SESSION_EVAL_PATH is None:
        compiled = any(item.get_closest_marker(m) is not None for m in ("compiled", "slow"))
        compiled = compiled and item.get_closest_marker("interpreted") is None
        os.environ["NMPCBENCH_EVAL_PATH"] = "auto" if compiled else "interpreted"


def pytest_unconfigure(config):
    if SESSION_EVAL_PATH is None:
        os.environ.pop("NMPCBENCH_EVAL_PATH", None)


@pytest.fixture(scope="session", autouse=True)
def _compiled_code_cache(tmp_path_factory):
    """Compiled libraries go to a folder of this test session (never the user's cache):
    ``NMPCBENCH_TEST_CACHE_DIR`` names one to reuse between sessions. Only the quick first
    build (``NMPCBENCH_FINAL_BUILD=never``, unless the session sets it): no optimized build
    in the background outlives the tests, and the numbers are those of the optimized build
    (:mod:`nmpcbench.compute.libcache`). Set in os.environ, so the workers and command lines
    the tests start use them too."""
    folder = os.environ.get("NMPCBENCH_TEST_CACHE_DIR") or str(
        tmp_path_factory.mktemp("compiled"))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("NMPCBENCH_CACHE_DIR", folder)
        mp.setenv("NMPCBENCH_FINAL_BUILD", os.environ.get("NMPCBENCH_FINAL_BUILD") or "never")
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
