"""NMPC: tracking with every solver and estimator, bounds, warm start, forced failures and the
fallback chain (IPOPT retry, plan, hold) with its per-step record, config.

Tracking bands: max |C - C_ref| over the last 20 % of the CSTR runs, seeds 0-3, every solver
and estimator, measured <= 6e-6 mol/l (Gaussian and uniform noise); asserted < 1e-4 (the
success band is 5e-3). Quadrotor case 1 (true state, deterministic) 3e-7 deg; asserted 0.01.
Cart and spring (16 s, PF): 3 of 4 seeds inside the 0.1 m success band; with the true state
all are. Quadrotor case 2 (EKF): the tail error is 1.6-3.0 deg over seeds 0-3 (measurement
noise 5.7 deg std, no process noise); asserted < 6 deg and never diverging.
"""

import numpy as np
import pytest

from nmpcbench.cli import main
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, controller_rng, make_problem, simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def tail_error(run, plant):
    K = run.n_steps
    e = np.abs(run.r - run.x[:, list(plant.reference.indices)]) * plant.reference.report_scale
    return float(np.max(e[int(0.8 * (K + 1)):]))


def check_run(run, plant, band):
    assert run.status == "ok"
    assert run.n_clipped == 0
    assert np.all(run.u >= plant.u_min) and np.all(run.u <= plant.u_max)
    assert tail_error(run, plant) < band


@pytest.mark.parametrize("params", [
    {"solver": "ipopt"}, {"solver": "sqp"}, {"solver": "rti"},
    {"solver": "sqp", "qp_solver": "hpipm"}, {"solver": "rti", "qp_solver": "osqp"},
])
def test_cstr_tracks_with_every_solver(cstr, params):
    for seed in range(2):
        run = simulate(cstr, create_controller("nmpc", params), seed)
        check_run(run, cstr, 1e-4)
        assert classify(run, cstr) == "success"
        assert not any(i["fallback"] for i in run.info)
        assert {i["source"] for i in run.info} == {"primary"}


@pytest.mark.parametrize("noise", ["gaussian", "uniform"])
@pytest.mark.parametrize("est", ["ekf", "ukf", "pf"])
def test_cstr_15min_tracks_with_every_estimator(noise, est):
    plant = create_plant("cstr", "15min", noise)
    run = simulate(plant, create_controller("nmpc", {"solver": "sqp", "estimator": est}), 0)
    check_run(run, plant, 1e-4)
    assert classify(run, plant) == "success"


def test_quadrotor_case1_full_state(quad1):
    run = simulate(quad1, create_controller("nmpc", {"solver": "sqp", "estimator": "true"}), 0)
    check_run(run, quad1, 0.01)


@pytest.mark.parametrize("params", [{"estimator": "ekf"}, {"estimator": "ukf"}])
def test_quadrotor_case2_estimated_rates(quad2, params):
    run = simulate(quad2, create_controller("nmpc", {"solver": "sqp", **params}), 1)
    check_run(run, quad2, 6.0)


def test_cart_spring_pf_and_true_state():
    plant = create_plant("cart_spring", "16s")
    true = simulate(plant, create_controller("nmpc", {"solver": "sqp", "estimator": "true"}), 0)
    assert classify(true, plant) == "success"
    ok = [classify(simulate(plant, create_controller("nmpc", {"solver": "sqp",
                                                              "estimator": "pf"}), s), plant)
          == "success" for s in range(4)]
    assert sum(ok) >= 2


def test_warm_start_cuts_ipopt_iterations(cstr):
    iters = {}
    for warm in ("shift", "none"):
        run = simulate(cstr, create_controller("nmpc", {"solver": "ipopt", "warm_start": warm}),
                       0, duration=2.0)
        iters[warm] = np.median([i["iter"] for i in run.info[1:]])
    # measured: median 2 iterations warm, 7 cold
    assert iters["shift"] <= iters["none"] - 3


def test_sqp_and_ipopt_reach_the_same_optimum(cstr):
    runs = [simulate(cstr, create_controller("nmpc", {"solver": s, "tol": 1e-9}), 0,
                     duration=1.0) for s in ("ipopt", "sqp")]
    np.testing.assert_allclose(runs[0].u, runs[1].u, rtol=1e-5)


def test_forced_solver_failure_is_recorded_and_survived(cstr):
    # one IPOPT iteration from a cold start cannot converge: every solve fails
    ctrl = create_controller("nmpc", {"solver": "ipopt", "max_iter": 1, "warm_start": "none"})
    run = simulate(cstr, ctrl, 0, duration=1.0)
    assert run.status == "ok" and len(run.info) == run.n_steps
    assert all(i["fallback"] and not i["success"] for i in run.info)
    assert {i["status"] for i in run.info} == {"Maximum_Iterations_Exceeded"}
    assert {i["source"] for i in run.info} == {"hold"}  # IPOPT is not retried with itself
    np.testing.assert_allclose(run.u, np.tile(cstr.u0, (run.n_steps, 1)))  # held the input


def _reset(plant, params):
    """A built and reset NMPC solving the full problem every step (the fallback tests force
    the full problem's solvers to fail; screening has its own tests in test_constraints)."""
    problem = make_problem(plant)
    ctrl = create_controller("nmpc", {"screening": "off", **params})
    ctrl.build(problem)
    ctrl.reset(controller_rng(0))
    return ctrl


def _fail(bound):
    """Make a bound solver of the chain "fail" from now on (it still runs; ``bound.seen``:
    its inputs at the last call)."""
    run = bound.run

    def failed():
        bound.seen = [a.copy() for a in bound.inp]
        run()
        return False, "forced failure", 0

    bound.run = failed
    return run


def test_fallback_applies_the_previous_plan_shifted(cstr):
    y = np.array([449.0])
    ctrl = _reset(cstr, {"solver": "sqp", "retry": "none"})
    assert ctrl.step(0, y).info["source"] == "primary"
    plan = ctrl.chain.plan.copy()
    run = _fail(ctrl.chain.primary)
    got = [ctrl.step(k, y) for k in range(1, 4)]
    np.testing.assert_allclose([s.u for s in got], plan[1:4])
    assert all(s.info["fallback"] and s.info["source"] == "plan_fallback" for s in got)
    assert ctrl.chain.n_fallbacks == 3
    hold = _reset(cstr, {"solver": "sqp", "retry": "none", "fallback": "hold"})
    u0 = hold.step(0, y).u
    _fail(hold.chain.primary)
    st = hold.step(1, y)
    np.testing.assert_allclose(st.u, u0)
    assert st.info["source"] == "hold"
    ctrl.chain.primary.run = run
    st = ctrl.step(4, y)
    assert not st.info["fallback"] and st.info["source"] == "primary"  # recovers


def test_plan_runs_out_then_holds(cstr):
    y = np.array([449.0])
    ctrl = _reset(cstr, {"solver": "sqp", "retry": "none"})
    ctrl.step(0, y)
    _fail(ctrl.chain.primary)
    N = ctrl.N
    sources = [ctrl.step(k, y).info["source"] for k in range(1, N + 2)]
    assert sources == ["plan_fallback"] * (N - 1) + ["hold"] * 2


def test_failed_fast_solve_is_retried_with_ipopt_from_the_same_warm_start(cstr):
    y = np.array([449.0])
    ctrl = _reset(cstr, {"solver": "sqp"})
    ref = _reset(cstr, {"solver": "ipopt"})
    for k in range(3):  # the same warm start on both: both converge to the same optimum
        ctrl.step(k, y), ref.step(k, y)
    _fail(ctrl.chain.primary)
    st = ctrl.step(3, y)
    assert st.info["source"] == "ipopt_fallback" and st.info["fallback"]
    assert not st.info["success"] and st.info["retry_status"] == "Solve_Succeeded"
    for mine, theirs in zip(ctrl.chain.retry.inp, ctrl.chain.primary.seen, strict=True):
        np.testing.assert_array_equal(mine, theirs)  # IPOPT started where SQP did
    np.testing.assert_allclose(st.u, ref.step(3, y).u, rtol=1e-6)
    np.testing.assert_allclose(st.u, ctrl.chain.plan[0])
    assert ctrl.chain.plan_pos == 0 and ctrl.chain.n_fallbacks == 0
    _fail(ctrl.chain.retry)  # both fail: the plan IPOPT made is applied next
    plan = ctrl.chain.plan.copy()
    st = ctrl.step(4, y)
    assert st.info["source"] == "plan_fallback" and st.info["retry_status"] == "forced failure"
    np.testing.assert_allclose(st.u, plan[1])


def test_exact_ipopt_retry_runs_the_exact_sqp_first_then_ipopt(cstr):
    y = np.array([449.0])
    ctrl = _reset(cstr, {"solver": "sqp", "retry": "exact-ipopt"})
    ref = _reset(cstr, {"solver": "ipopt"})
    exact, ipopt = ctrl.chain.retries
    assert exact.solver.name == "sqp" and ipopt.solver.name == "ipopt"
    assert ctrl.chain.retry is ipopt  # the last resort
    for k in range(3):
        ctrl.step(k, y), ref.step(k, y)
    _fail(ctrl.chain.primary)
    st = ctrl.step(3, y)
    assert st.info["source"] == "exact_fallback" and st.info["fallback"]
    for mine, theirs in zip(exact.inp, ctrl.chain.primary.seen, strict=True):
        np.testing.assert_array_equal(mine, theirs)  # the exact SQP started where GN did
    np.testing.assert_allclose(st.u, ref.step(3, y).u, rtol=1e-6)
    _fail(exact)  # the exact SQP fails too: IPOPT, from the same warm start
    st = ctrl.step(4, y)
    assert st.info["source"] == "ipopt_fallback"
    for mine, theirs in zip(ipopt.inp, ctrl.chain.primary.seen, strict=True):
        np.testing.assert_array_equal(mine, theirs)
    np.testing.assert_allclose(st.u, ref.step(4, y).u, rtol=1e-6)
    _fail(ipopt)  # all three fail: the plan IPOPT made
    plan = ctrl.chain.plan.copy()
    st = ctrl.step(5, y)
    assert st.info["source"] == "plan_fallback" and st.info["retry_status"] == "forced failure"
    np.testing.assert_allclose(st.u, plan[1])


def test_exact_ipopt_retry_needs_a_gauss_newton_sqp(cstr):
    """Where the primary is not the Gauss-Newton SQP, the exact SQP is no retry: IPOPT only."""
    for params in ({"solver": "sqp", "hessian": "exact"}, {"solver": "fatrop"},
                   {"solver": "rti"}):
        ctrl = _reset(cstr, {**params, "retry": "exact-ipopt"})
        assert [b.solver.name for b in ctrl.chain.retries] == ["ipopt"], params


@pytest.mark.parametrize("solver", ["sqp", "fatrop"])
def test_stats_on_failure_only_changes_the_record(cstr, solver):
    runs = {st: simulate(cstr, create_controller("nmpc", {"solver": solver, "stats": st}), 0,
                         duration=1.0) for st in ("always", "on_failure")}
    np.testing.assert_array_equal(runs["always"].u, runs["on_failure"].u)
    assert all(i["iter"] >= 0 for i in runs["always"].info)
    assert all(i["iter"] == -1 and i["success"] for i in runs["on_failure"].info)
    # a failure is still seen, with the solver's own status
    fail = _reset(cstr, {"solver": solver, "max_iter": 1, "warm_start": "none", "retry": "none"})
    st = fail.step(0, np.array([449.0]))
    assert not st.info["success"] and st.info["source"] == "hold"
    assert not st.info["status"].startswith("exception") and st.info["iter"] >= 1


def test_ipopt_has_no_retry(cstr):
    assert _reset(cstr, {"solver": "ipopt"}).chain.retry is None
    assert _reset(cstr, {"solver": "rti", "retry": "none"}).chain.retry is None
    assert _reset(cstr, {"solver": "rti"}).chain.retry.solver.name == "ipopt"


@pytest.mark.parametrize("params", [
    {"solver": "ipopt"}, {"solver": "sqp"}, {"solver": "sqp", "qp_solver": "hpipm"},
    {"solver": "sqp", "qp_solver": "osqp"}, {"solver": "sqp", "qp_solver": "qpoases"},
    {"solver": "rti"}, {"solver": "rti", "qp_solver": "hpipm"}, {"solver": "fatrop"},
])
def test_every_solver_option_builds_and_solves_a_cstr_step(cstr, params):
    y = np.array([449.0])
    ctrl = _reset(cstr, {**params, "retry": "none"})
    st = ctrl.step(0, y)
    assert st.info["success"] and st.info["source"] == "primary", st.info
    if params["solver"] != "rti":  # converged: the same optimum as IPOPT
        ref = _reset(cstr, {"solver": "ipopt", "tol": 1e-9})
        np.testing.assert_allclose(st.u, ref.step(0, y).u, rtol=1e-4)


def test_solver_exception_falls_back(cstr):
    ctrl = _reset(cstr, {"solver": "sqp", "retry": "none"})

    def boom():
        raise RuntimeError("NaN detected in the model")

    ctrl.chain.primary.buffered = type("Boom", (), {"__call__": lambda self: boom()})()
    st = ctrl.step(0, np.array([449.0]))
    assert st.info["fallback"] and st.info["status"].startswith("exception")
    assert st.info["source"] == "hold"
    np.testing.assert_allclose(st.u, cstr.u0)


def test_nmpc_is_deterministic_with_pf(cstr):
    a = simulate(cstr, create_controller("nmpc", {"solver": "sqp", "estimator": "pf"}), 4,
                 duration=1.0)
    b = simulate(cstr, create_controller("nmpc", {"solver": "sqp", "estimator": "pf"}), 4,
                 duration=1.0)
    np.testing.assert_array_equal(a.u, b.u)


def test_config_errors(cstr):
    with pytest.raises(ConfigError, match="solver"):
        create_controller("nmpc", {"solver": "snopt"})
    with pytest.raises(ConfigError, match="unknown parameter"):
        create_controller("nmpc", {"horizn": 5})
    with pytest.raises(ConfigError, match="horizon"):
        simulate(cstr, create_controller("nmpc", {"horizon": 0}), 0, duration=0.1)
    with pytest.raises(ConfigError, match="q needs"):
        simulate(cstr, create_controller("nmpc", {"q": [1.0, 2.0]}), 0, duration=0.1)


def test_describe_reports_physical_weights(cstr):
    ctrl = create_controller("nmpc")
    run = simulate(cstr, ctrl, 0, duration=0.1)
    cfg = run.meta["controller_config"]
    assert cfg["horizon_used"] == 10  # Table 2's T_p for the CSTR
    assert cfg["Q"] == pytest.approx([1 / 0.005**2]) and cfg["R"] == pytest.approx([1 / 40**2])


def test_cli_nmpc_with_pf_and_sqp(capsys):
    code = main(["simulate", "--plant", "cstr", "--controller", "nmpc", "--estimator", "pf",
                 "--set", "solver=sqp", "--duration", "1"])
    assert code == 0
    assert "ISE" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize(("name", "case", "est"), [
    ("cstr", "6.5min", "ekf"), ("cstr", "15min", "ekf"), ("cart_spring", "16s", "ekf"),
    ("quadrotor", "case1", "true"), ("quadrotor", "case2", "ekf")])
def test_default_solver_gives_ipopts_closed_loop(name, case, est):
    # benchmarks/bench_nmpc_solvers.py does this on 100 seeds; measured: |dISE| / ISE < 1e-6
    plant = create_plant(name, case)
    loops = [ClosedLoop(plant, create_controller("nmpc", {"estimator": est, **p}))
             for p in ({}, {"solver": "ipopt"})]  # built once, reset per seed
    for seed in range(4):
        runs = [loop.run(seed) for loop in loops]
        assert classify(runs[0], plant) == classify(runs[1], plant)
        ise = [evaluate(r, "sum")["ISE"] for r in runs]
        assert ise[0] == pytest.approx(ise[1], rel=1e-4)
        assert {i["source"] for i in runs[0].info} == {"primary"}


def test_a_failed_screening_solve_goes_straight_to_the_retry(cstr):
    """Where the problem without constraints fails, the full problem goes to IPOPT at once
    (the primary solver is not run); with no retry the primary solver gets it."""
    y = np.array([449.0])
    ctrl = _reset(cstr, {"screening": "on"})
    ctrl.step(0, y)
    _fail(ctrl.chain.screen.bound)
    ran = []
    run = ctrl.chain.primary.run
    ctrl.chain.primary.run = lambda: ran.append(1) or run()
    st = ctrl.step(1, y)
    assert st.info["screen"] == "failed" and st.info["status"] == "screen_failed"
    assert st.info["source"] == "ipopt_fallback" and not ran
    alone = _reset(cstr, {"screening": "on", "retry": "none"})
    alone.step(0, y)
    _fail(alone.chain.screen.bound)
    st = alone.step(1, y)
    assert st.info["screen"] == "failed" and st.info["source"] == "primary"
