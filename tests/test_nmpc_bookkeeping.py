"""The fused bookkeeping of the NMPC chain (controllers/nmpc/bookkeeping.py) against the numpy
path it replaces: the same bits (signed zeros included) for the same inputs, and a rejected
screening plan leaves the accepted plan for the fallback."""

import numpy as np
import pytest

from nmpcbench.controllers.nmpc import chain as chain_mod
from nmpcbench.controllers.nmpc.bookkeeping import PREPARED, worth_fusing
from nmpcbench.controllers.nmpc.bound import LAM_G, LAM_X, X
from nmpcbench.controllers.nmpc.chain import SolverChain
from nmpcbench.core.constraints import Constraint
from nmpcbench.core.simulate import ClosedLoop, simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit (``assert_array_equal`` takes -0.0 for +0.0)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def _pair(bound):
    return bound.solver if bound.then is None else (bound.solver, bound.then.solver)


def _chains(plant_name: str, case: str, params: dict) -> tuple[SolverChain, SolverChain]:
    """The controller's chain (fused) and one on the same solvers with the numpy path."""
    plant = create_plant(plant_name, case)
    ctrl = create_controller("nmpc", {"estimator": "true", **params})
    ClosedLoop(plant, ctrl)  # builds it
    fused = ctrl.chain
    assert fused.fused and fused._prep is not None
    screen = None if fused.screen is None else (fused.screen.sc, _pair(fused.screen.bound))
    plain = SolverChain(ctrl.ocp, _pair(fused.primary), None, "plan", True, fused._cold,
                        screen, fused.tol, fused=False)
    assert plain._prep is None and plain._commit is None
    return fused, plain


def _prepare_both(fused: SolverChain, plain: SolverChain, rng: np.random.Generator) -> None:
    """The same random warm start and step data through both chains' step 1."""
    ocp = fused.ocp
    n, s = ocp.nz - ocp.u_idx.shape[1], ocp.u_idx.shape[1]
    warm = [rng.normal(size=a.size) for a in fused._next]
    for chain in (fused, plain):
        for dst, src in zip(chain._next, warm, strict=True):
            dst[:] = src
    x_hat = ocp.z_offset[:n] + ocp.z_scale[:n] * rng.normal(size=n)
    u_prev = ocp.z_offset[n:] - ocp.z_scale[n:] * rng.uniform(0, 1, size=s)
    ref = rng.normal(size=fused.primary.inp[1].size)
    fused._prepare(x_hat, u_prev, ref)
    plain._prepare(x_hat, u_prev, ref)
    if plain.screen is not None:
        plain.screen.gather(plain.primary.inp)


@pytest.mark.parametrize("plant, case, params", [
    ("cstr", "6.5min", {}),
    ("quadrotor", "case2", {}),
    ("van_de_vusse", "dompc", {"horizon": 4,
                               "robust": {"parameters": {"alpha": [1.0, 1.05]}, "horizon": 2}}),
])
def test_prepare_writes_what_the_numpy_path_writes(plant, case, params):
    fused, plain = _chains(plant, case, params)
    rng = np.random.default_rng(3)
    for _ in range(2):
        _prepare_both(fused, plain, rng)
        pairs = [(fused.primary, plain.primary)]
        if fused.screen is not None:
            pairs.append((fused.screen.bound, plain.screen.bound))
        else:  # the scenario tree: its own rate index arrays
            assert fused.ocp.rates is not None
        for a, b in pairs:
            for i in PREPARED:
                assert _same(a.inp[i], b.inp[i]), i
    assert not np.array_equal(fused.primary.inp[0], fused._next[0])  # z_0 and rates written


@pytest.mark.parametrize("plant, case", [("cstr", "6.5min"), ("quadrotor", "case2"),
                                         ("bioreactor", "setpoint")])
def test_commit_writes_what_the_numpy_path_writes(plant, case):
    fused, plain = _chains(plant, case, {})
    rng = np.random.default_rng(4)
    negative_zero = False
    for _ in range(3):
        # a screening solution (random, so half its entries are negative: x * 0 = -0.0)
        for i in (X, LAM_X, LAM_G):
            v = rng.normal(size=fused.screen.bound.out[i].size)
            fused.screen.bound.out[i][:] = v
            plain.screen.bound.out[i][:] = v
        side = fused._side
        fused._commit[1 - side]()
        violated = plain.screen.violates()
        assert (fused._commit.violation[0] > 0.0) == violated
        assert _same(fused._commit.violation, plain.screen._v_out)
        plain.screen.lift()
        plain._accept(plain.screen.x, plain.screen.lam_x, plain.screen.lam_g)
        assert _same(fused._plans[1 - side], plain._plan_w)
        for a, b in zip(fused._next, plain._next, strict=True):
            assert _same(a, b)
        u, _ = plain._apply(True, {}, np.zeros(fused.ocp.u_idx.shape[1]))
        assert _same(fused._commit.u, u)
        keep = fused.ocp.shift_keep == 0.0
        negative_zero |= bool(np.signbit(plain._next[0][keep]).any())
    assert negative_zero  # the comparison sees the sign of the kept-out entries


def test_a_rejected_screening_plan_leaves_the_accepted_plan_for_the_fallback(cstr):
    ctrl = create_controller("nmpc", {"estimator": "true"})
    ClosedLoop(cstr, ctrl)
    chain = ctrl.chain
    x = cstr.x0 + np.array([0.0, 1.5])
    u0, info = chain.solve(x, cstr.u0, ctrl.problem.reference_window(1, ctrl.N).ravel())
    assert info["screen"] == "kept"
    plan, solution = chain.plan.copy(), chain.solution
    np.testing.assert_array_equal(u0, plan[0])
    # a later screening solve whose plan is rejected: its commit writes the other side
    out = chain.screen.bound.out
    out[X][:] = 1e3
    chain._commit[1 - chain._side]()
    assert chain._commit.violation[0] > 0.0
    chain._fall_back()
    u1, info = chain._apply(False, {}, u0)
    assert info["source"] == "plan_fallback"
    np.testing.assert_array_equal(u1, plan[1])
    assert _same(chain.solution, solution)


def test_fusing_is_chosen_by_the_problems_size():
    assert worth_fusing(63) and worth_fusing(1286)  # CSTR; the non-minimum-phase tank, 80
    assert not worth_fusing(6406)  # the tank with horizon 400: numpy costs less there


@pytest.mark.filterwarnings("ignore:invalid value encountered")
def test_commit_finite_is_nan_exactly_where_the_solution_is_not_finite():
    fused, _ = _chains("cstr", "6.5min", {})
    out, commit = fused.screen.bound.out[X], fused._commit
    for bad in (None, np.inf, -np.inf, np.nan):
        out[:] = np.linspace(-1e300, 1e300, out.size)
        if bad is not None:
            out[out.size // 2] = bad
        commit[0]()
        assert np.isnan(commit.finite[0]) == (bad is not None)
    assert not fused.screen.bound.check_finite  # the chain asks the commit instead
    assert fused.primary.check_finite


@pytest.mark.parametrize("params", [{}, {"max_iter": 2, "retry": "none", "fallback": "plan"}])
def test_closed_loops_where_a_constraint_binds_are_the_numpy_paths(monkeypatch, params):
    """Screening rejects plans (``violates``) and, with two iterations and no retry, the
    plan fallback runs: the fused chain's closed loop is the numpy chain's, bit for bit."""
    from test_constraints import twin

    plant = twin((Constraint("p", upper=0.8, kind="soft", unit="m"),), ref=1.0)
    runs = []
    for fuse in (True, False):
        monkeypatch.setattr(chain_mod, "worth_fusing", lambda n, f=fuse: f)
        ctrl = create_controller("nmpc", {"horizon": 20, "estimator": "true", **params})
        runs.append(simulate(plant, ctrl, 0))
        assert ctrl.chain.fused is fuse
    fused, plain = runs
    assert _same(fused.u, plain.u) and _same(fused.x_hat, plain.x_hat)
    assert fused.info == plain.info
    assert "violates" in {i["screen"] for i in fused.info}
    if params:
        assert "plan_fallback" in {i["source"] for i in fused.info}
