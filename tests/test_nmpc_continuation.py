"""NMPC's chain: the warm start's multipliers (``warm_multipliers``) and the exact-Hessian
continuation of an unconverged Gauss-Newton SQP (``continuation``).

- ``"complementary"`` (default): the accepted full solution's multipliers of bounds and
  inequality rows that it keeps strictly (by more than ``tol``) are zeroed before they become
  the next warm start; HPIPM's interior point returns them small but nonzero (so does IPOPT),
  which an active-set QP (qrqp) reads as active bounds.
- ``continuation = "exact"``: where the Gauss-Newton SQP stops unconverged (after
  ``continuation_after`` iterations), the exact-Hessian SQP continues from its iterate and
  multipliers; where that fails too, the retry starts from the step's warm start as before.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from nmpcbench.controllers.nmpc import bound
from nmpcbench.controllers.nmpc import chain as chain_mod
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import controller_rng, make_problem
from nmpcbench.plugins.registry import create_controller

_X0, _LAM_X0, _LAM_G0 = bound.X0, bound.LAM_X0, bound.LAM_G0
_X, _G, _LAM_X, _LAM_G = bound.X, bound.G, bound.LAM_X, bound.LAM_G
Y = np.array([449.0])  # a CSTR measurement away from the set point: the plan moves


def _reset(plant, params):
    """A built and reset NMPC solving the full problem every step."""
    ctrl = create_controller("nmpc", {"screening": "off", **params})
    ctrl.build(make_problem(plant))
    ctrl.reset(controller_rng(0))
    return ctrl


def test_complementary_zeroes_the_multipliers_of_strictly_kept_bounds_and_rows():
    inf = np.inf
    # x: fixed, at its lower bound, free, at its upper bound, unbounded
    x = np.array([1.0, 0.0, 0.5, 2.0, 3.0])
    lbx, ubx = np.array([1.0, 0.0, 0.0, 0.0, -inf]), np.array([1.0, 1.0, 1.0, 2.0, inf])
    # g: an equality row, an inactive inequality, an active one (at its upper bound 0)
    g = np.array([0.0, -0.3, -1e-8])
    lbg, ubg = np.array([0.0, -inf, -inf]), np.zeros(3)
    lam_x, lam_g = np.array([5.0, -2.0, 1e-9, 3.0, 1e-10]), np.array([7.0, 1e-8, 4.0])
    bound = SimpleNamespace(
        inp=[None, None, lbx, ubx, lbg, ubg, None, None],
        out=[x, None, g, lam_x, lam_g])
    chain = SimpleNamespace(tol=1e-6)
    chain_mod.SolverChain._complementary(chain, bound)
    np.testing.assert_array_equal(lam_x, [5.0, -2.0, 0.0, 3.0, 0.0])
    np.testing.assert_array_equal(lam_g, [7.0, 0.0, 4.0])


def test_complementary_warm_start_has_no_multiplier_of_a_free_input(cstr):
    """HPIPM leaves nonzero multipliers on free input bounds; the default warm start does
    not, and keeps the rest of the solution bit for bit."""
    got = {}
    for mode in ("as_returned", "complementary"):
        ctrl = _reset(cstr, {"qp_solver": "hpipm", "warm_multipliers": mode})
        st = ctrl.step(0, Y)
        assert st.info["source"] == "primary"
        b = ctrl.chain.primary
        free = (b.out[_X] - b.inp[2] > 1e-6) & (b.inp[3] - b.out[_X] > 1e-6)
        got[mode] = (st.u, b.out[_LAM_X].copy(), b.out[_LAM_G].copy(), free,
                     b.inp[_LAM_X0].copy())
    u_ret, lx_ret, lg_ret, free, _ = got["as_returned"]
    u_com, lx_com, lg_com, free_c, lx0_com = got["complementary"]
    bounded = free & np.isfinite(ctrl.ocp.lbx) & np.isfinite(ctrl.ocp.ubx)  # free inputs
    assert bounded.any() and np.all(lx_ret[bounded] != 0.0)  # the interior point's
    np.testing.assert_array_equal(free, free_c)
    assert np.all(lx_com[free] == 0.0)
    np.testing.assert_array_equal(lx_com[~free], lx_ret[~free])
    g, lbg, ubg = ctrl.chain.primary.out[_G], ctrl.ocp.lbg, ctrl.ocp.ubg
    kept = (g - lbg > 1e-6) & (ubg - g > 1e-6)  # inequality rows it keeps strictly
    assert kept.any() and np.all(lg_ret[kept] != 0.0) and np.all(lg_com[kept] == 0.0)
    np.testing.assert_array_equal(lg_com[~kept], lg_ret[~kept])  # the gaps among them
    np.testing.assert_array_equal(u_com, u_ret)
    assert np.count_nonzero(lx0_com) < np.count_nonzero(lx_ret)  # the next warm start


def test_continuation_starts_from_the_gauss_newton_iterate(cstr):
    ctrl = _reset(cstr, {"continuation": "exact", "continuation_after": 1, "retry": "none"})
    ref = _reset(cstr, {"continuation": "none"})  # the Gauss-Newton SQP to convergence
    primary = ctrl.chain.primary
    assert primary.then is not None and primary.then.solver.name == "sqp"
    evaluate, seen = primary.then._evaluate, []

    def watched():
        seen.append((primary.then.inp[_X0].copy(), primary.out[_X].copy(),
                     primary.inp[_X0].copy()))
        return evaluate()

    primary.then._evaluate = watched
    span = float(np.max(cstr.u_max - cstr.u_min))
    for k in range(3):
        st, want = ctrl.step(k, Y), ref.step(k, Y)
        assert st.info["source"] == "primary" and st.info["success"]
        np.testing.assert_allclose(st.u, want.u, rtol=0, atol=1e-5 * span)
    assert primary.n_continued == primary.n_continued_ok == len(seen) >= 1
    for start, iterate, warm in seen:
        np.testing.assert_array_equal(start, iterate)  # from the one GN iteration's point
        assert not np.array_equal(start, warm)


def test_reset_starts_the_continuation_counts_of_an_episode_at_zero(cstr):
    ctrl = create_controller("nmpc", {"continuation_after": 1})  # screening on (default)
    ctrl.build(make_problem(cstr))
    bounds = (ctrl.chain.primary, ctrl.chain.screen.bound)
    counts = []
    for _ in range(2):
        ctrl.reset(controller_rng(0))
        assert [(b.n_continued, b.n_continued_ok) for b in bounds] == [(0, 0), (0, 0)]
        for k in range(3):
            ctrl.step(k, Y)
        counts.append([(b.n_continued, b.n_continued_ok) for b in bounds])
    assert sum(n for n, _ in counts[0]) >= 1
    assert counts[1] == counts[0]  # the second episode's alone, not both episodes'


def test_a_failed_continuation_hands_the_warm_start_to_the_retry(cstr):
    ctrl = _reset(cstr, {"continuation": "exact", "continuation_after": 1,
                         "continuation_max_iter": 1, "warm_start": "none"})
    primary, retry = ctrl.chain.primary, ctrl.chain.retry
    seen: dict[str, list] = {"gn": [], "ipopt": []}

    def watch(obj, attr, key):
        call = getattr(obj, attr)

        def watched():
            seen[key].append([a.copy() for a in obj.inp])
            return call()

        setattr(obj, attr, watched)

    watch(primary, "_evaluate", "gn")
    watch(retry, "run", "ipopt")
    st = ctrl.step(0, Y)  # from the cold guess neither one iteration converges
    assert primary.n_continued == 1 and primary.n_continued_ok == 0
    assert st.info["source"] == "ipopt_fallback" and not st.info["success"]
    for i in (_X0, _LAM_X0, _LAM_G0):  # IPOPT started where the Gauss-Newton SQP did
        np.testing.assert_array_equal(seen["ipopt"][0][i], seen["gn"][0][i])


def test_continuation_only_continues_a_nominal_gauss_newton_sqp(cstr):
    screened = create_controller("nmpc", {})  # the default
    screened.build(make_problem(cstr))
    assert screened.chain.screen.bound.then is not None  # the screening solve too
    assert screened.chain.primary.then is not None
    for params in ({"continuation": "none"}, {"continuation": "exact", "hessian": "exact"},
                   {"continuation": "exact", "solver": "fatrop"},
                   {"continuation": "exact", "solver": "ipopt"},
                   {"continuation": "exact", "solver": "rti"},
                   {"max_iter": 10}):  # max_iter bounds both: none left to continue
        ctrl = _reset(cstr, params)
        assert ctrl.chain.primary.then is None, params
    assert _reset(cstr, {"max_iter": 11}).chain.primary.then is not None


@pytest.mark.parametrize("params", [
    {"continuation": "newton"}, {"continuation_after": 0}, {"continuation_max_iter": 0},
    {"continuation_after": 2.5}, {"warm_multipliers": "zero"},
])
def test_config_errors(params):
    with pytest.raises(ConfigError):
        create_controller("nmpc", params)
