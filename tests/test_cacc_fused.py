"""The fused CACC inner loop against the numpy reference: pieces, one step, closed loop."""

import casadi as ca
import numpy as np
import pytest

from nmpcbench.compute import codegen
from nmpcbench.controllers.cacc import colony
from nmpcbench.controllers.cacc import fused_graph as fg
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import controller_rng, make_problem, simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def _mx(fn, *arrays):
    """Evaluate ``fn`` on MX symbols shaped like ``arrays`` (given in CasADi layout: a colony
    (d, N), costs (1, N), 1-d arrays are columns); one numpy array per output."""
    args = [np.asarray(a, float).reshape(-1, 1) if np.ndim(a) == 1 else np.asarray(a, float)
            for a in arrays]
    syms = [ca.MX.sym("a", *a.shape) for a in args]
    outs = fn(*syms)
    outs = list(outs) if isinstance(outs, tuple) else [outs]
    res = ca.Function("f", syms, outs).call(args)
    return [np.asarray(v) for v in res] if len(outs) > 1 else np.asarray(res[0])


@pytest.mark.parametrize("method", ["reflect", "clip", "resample"])
def test_box_matches_numpy(method):
    rng = np.random.default_rng(0)
    box = colony.Box(np.array([0.0, -1.0, 2.0]), np.array([1.0, 3.0, 2.0]), method)
    chi = rng.normal(0.5, 4.0, (50, 3))
    u01 = rng.random(chi.shape)
    ref = chi[:, 1:].copy()
    box.apply(ref, u01[:, 1:], slice(1, 3))
    got = _mx(lambda p, u: fg.box_apply(p, box, slice(1, 3), u), chi[:, 1:].T, u01[:, 1:].T)
    assert np.array_equal(got.T, ref)  # same operations: bit for bit


def test_costs_width_and_selection_match_numpy():
    rng = np.random.default_rng(1)
    terms = rng.random((9, 5)) * [1, 0, 3, 2, 5]  # an all-zero term
    terms[4, 2] = np.inf  # a blown-up ant
    terms[6] = terms[2]  # a tie with ant 2
    best_terms, w = rng.random(5), np.array([10.0, 1.0, 5.0, 1.0, 0.1])
    J_ref, Jb_ref = colony.normalized_costs(terms, best_terms, w)
    J, Jb = _mx(lambda t, b, ww: fg.normalized_costs(t, b, ww), terms.T, best_terms, w)
    assert np.allclose(J.ravel(), J_ref, rtol=1e-15) and J[0, 4] == np.inf
    assert np.isclose(Jb.item(), Jb_ref, rtol=1e-15)
    J0_ref, _ = colony.normalized_costs(terms, None, w)
    J0 = _mx(lambda t, ww: fg.normalized_costs(t, None, ww)[0], terms.T, w)
    assert np.allclose(J0.ravel(), J0_ref, rtol=1e-15)
    # argmin with ties: the lowest index, like np.argmin
    Jt = np.array([3.0, 1.0, 2.0, 1.0, np.inf])
    m, hot = _mx(fg.first_min, Jt[None, :])
    assert m.item() == 1.0 and np.argmax(hot) == np.argmin(Jt) == 1 and hot.sum() == 1
    # eq. 18, its guards (ties left out; all tie -> unweighted) and eq. 19
    chi = rng.normal(size=(9, 4))
    best = chi[1].copy()
    for Jv, Jbest in ((J_ref, float(np.min(J_ref))), (np.full(9, 2.0), 2.0),
                      (J_ref, np.inf)):
        ref = colony.pheromone_width(chi, Jv.copy(), best, Jbest)
        got = _mx(lambda p, j, b, jb: fg.pheromone_width(p, j, b, jb), chi.T, Jv[None, :],
                  best, np.array([Jbest]))
        assert np.allclose(got.ravel(), ref, rtol=1e-14)
    for n_top in (1, 3, 9):
        ref = colony.top_mean(chi, J_ref, n_top)
        got = _mx(lambda p, j, n=n_top: fg.top_mean(p, j, n), chi.T, J_ref[None, :])
        assert np.allclose(got.ravel(), ref, rtol=1e-14)
    # eq. 19 with fewer finite ants than N_t: the infinite ones fill up, none twice
    Jinf = np.array([np.inf, 1.0, np.inf, np.inf])
    got = _mx(lambda p, j: fg.top_mean(p, j, 3), chi[:4].T, Jinf[None, :])
    assert np.allclose(got.ravel(), chi[[1, 0, 2]].mean(axis=0), rtol=1e-14)


def _pair(name, case, params, path="auto", seed=0):
    """A numpy and a fused controller reset identically on the same problem."""
    plant = create_plant(name, case)
    problem = make_problem(plant, duration=plant.duration)
    out = []
    for loop in ("numpy", "fused"):
        c = create_controller("cacc", dict(params, inner_loop=loop, eval_path=path))
        c.build(problem)
        c.reset(controller_rng(seed))
        out.append(c)
    return plant, out


def _assert_same_step(plant, ctrls, k, y, rtol):
    """One step of both; outputs equal to ``rtol`` of the search range (J: relative)."""
    a, b = ctrls
    sa, sb = a.step(k, y), b.step(k, y)
    width = np.where(a.box.width > 0, a.box.width, 1.0)
    assert np.all(np.abs(a.chi - b.chi) <= rtol * width), k
    assert np.all(np.abs(a.carried - b.carried) <= rtol * width), k
    assert np.all(np.abs(sa.u - sb.u) <= rtol * (plant.u_max - plant.u_min)), k
    x_scale = np.where(plant.x_max > plant.x_min, plant.x_max - plant.x_min, 1.0)
    assert np.all(np.abs(sa.x_hat - sb.x_hat) <= rtol * x_scale), k
    assert np.isclose(sa.info["J_min_last"], sb.info["J_min_last"], rtol=rtol, atol=0), k


CONFIGS = [
    ("cstr", "6.5min", {}), ("cstr", "6.5min", {"variant": "robust"}),
    ("cstr", "6.5min", {"bounds": "clip", "output": "best"}),
    ("cstr", "6.5min", {"variant": "robust", "bounds": "resample", "sigma_floor": 0.2,
                        "N_t": 20}),
    ("cart_spring", "16s", {}), ("cart_spring", "16s", {"variant": "robust"}),
    ("cart_spring", "16s", {"variant": "robust", "prediction_noise": True,
                            "bounds": "resample"}),
    ("quadrotor", "case1", {}), ("quadrotor", "case1", {"mode": "joint"}),
    ("quadrotor", "case2", {}), ("quadrotor", "case2", {"variant": "robust"}),
    ("quadrotor", "case1", {"variant": "robust", "T_c": 2}),
    ("quadrotor", "case2", {"T_c": 1}), ("cstr", "6.5min", {"variant": "robust", "T_c": 3}),
    ("cstr", "6.5min", {"variant": "robust_blocked"}),
    ("cart_spring", "16s", {"variant": "robust", "estimator": "ekf", "T_c": 2}),
]


@pytest.mark.parametrize(("name", "case", "params"), CONFIGS)
def test_one_step_matches_numpy(name, case, params):
    """Same random numbers, same colony: the first step (initial colony) and, from the numpy
    controller's state, a propagated one (carry_best included) agree to 1e-8 of the search
    range. (The colony amplifies rounding: a 1-ulp perturbation of J alone moves a 10-iteration
    step by up to ~1e-9, so this is rounding, not a tolerance for differences in logic.)
    The path is the session's (interpreted in the tests, tests/conftest.py)."""
    _check_one_step(name, case, params, "auto")


@pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")
def test_one_step_matches_numpy_compiled():
    """The same on the compiled path (the optimized library, all l_max iterations), for the
    CSTR robust variant."""
    _check_one_step("cstr", "6.5min", {"variant": "robust"}, "compiled")


def _check_one_step(name, case, params, path):
    plant, (a, b) = _pair(name, case, params, path=path)
    if path != "auto":
        assert a.eval_path == b.eval_path == path
    y = plant.x0 if plant.full_state else np.asarray(plant.h(plant.x0)).ravel()
    _assert_same_step(plant, (a, b), 0, y, 1e-8)
    # continue from the numpy controller's state exactly
    np.copyto(b.chi, a.chi)
    b.carried, b.x_hat, b.u_dec, b.u_applied = (a.carried.copy(), a.x_hat.copy(),
                                                a.u_dec.copy(), a.u_applied.copy())
    b.loop.x_prior[...] = a.loop.x_prior
    b.rng.bit_generator.state = a.rng.bit_generator.state
    _assert_same_step(plant, (a, b), 1, y * (1 + 1e-3), 1e-8)


@pytest.mark.parametrize(("name", "case", "params"), [
    ("cstr", "6.5min", {}), ("cstr", "6.5min", {"variant": "robust"}),
    ("cart_spring", "16s", {"bounds": "resample"}), ("quadrotor", "case2", {}),
    ("quadrotor", "case2", {"variant": "robust", "T_c": 2})])
@pytest.mark.parametrize("path", ["compiled", "interpreted"])
def test_two_iterations_agree_to_rounding(name, case, params, path):
    """With l_max = 2 (one pheromone sampling) there is little to amplify: 1e-12, on both
    evaluation paths (the interpreted fallback included)."""
    plant, ctrls = _pair(name, case, dict(params, l_max=2), path=path)
    assert ctrls[1].eval_path == path
    y = plant.x0 if plant.full_state else np.asarray(plant.h(plant.x0)).ravel()
    _assert_same_step(plant, ctrls, 0, y, 1e-12)


def test_fused_is_deterministic_and_validated(cstr):
    runs = [simulate(cstr, create_controller("cacc", {"inner_loop": "fused"}), s,
                     duration=1.0) for s in (3, 3, 4)]
    assert np.array_equal(runs[0].u, runs[1].u) and not np.array_equal(runs[0].u, runs[2].u)
    with pytest.raises(ConfigError, match="inner_loop"):
        simulate(cstr, create_controller("cacc", {"inner_loop": "jit"}), 0, duration=cstr.dt)


def test_closed_loop_statistics_agree():
    """Closed loop the runs drift apart (rounding, amplified), but the outcome must not:
    CSTR 6.5 min, robust variant, seeds 0-5: every run of both loops succeeds and the mean
    ISE agrees within 10 % (measured over 20 seeds in benchmarks/compare_inner_loops.py)."""
    plant = create_plant("cstr", "6.5min")
    ise = {}
    for loop in ("numpy", "fused"):
        runs = [simulate(plant, create_controller("cacc", {"variant": "robust",
                                                           "inner_loop": loop}), s)
                for s in range(6)]
        assert all(classify(r, plant) == "success" for r in runs), loop
        ise[loop] = np.mean([evaluate(r, "sum")["ISE"] for r in runs])
    assert abs(ise["fused"] - ise["numpy"]) < 0.1 * ise["numpy"]
