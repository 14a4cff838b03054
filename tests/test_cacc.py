"""CACC: configuration, determinism, modes, bounds and closed-loop behaviour.

Closed-loop thresholds were measured over seeds 0-3 (and 50 seeds in
``benchmarks/study_cacc.py``); each test's docstring gives the numbers.
"""

import numpy as np
import pytest

from nmpcbench.cli import main
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import rmse
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def _open_loop_rmse(plant, run):
    """RMSE of the noise-free prediction from the initial estimate under the applied inputs."""
    model = plant.discretize()
    x, X = plant.x_hat0.copy(), [plant.x_hat0.copy()]
    for k in range(run.n_steps - 1):
        x = model.step(x, run.u[k])
        X.append(x)
    return rmse(run.x[: run.n_steps], np.array(X))


def _tail_error(plant, run, tail=0.25):
    idx = list(plant.reference.indices)
    sel = run.t >= run.t[-1] * (1 - tail)
    err = np.abs(run.x[sel][:, idx] - run.r[sel]) * np.asarray(plant.reference.report_scale)
    return err.mean(axis=0)


def test_table2_defaults_variants_and_overrides(cstr, quad1, quad2):
    ctrl = create_controller("cacc")
    simulate(cstr, ctrl, 0, duration=cstr.dt)
    d = ctrl.describe()
    assert (d["w_EE"], d["w_TE"], d["w_CE"], d["w_CS"]) == (10, 5, 1, 0.1)
    assert (d["T_p"], d["sigma_v"], d["N"], d["l_max"], d["N_t"]) == (10, 0.01, 20, 10, 4)
    assert d["variant"] == "paper" and d["coupling"] == "joint" and d["mode"] == "joint"
    assert d["inner_loop"] == "fused"
    assert d["eval_path_used"] in ("compiled", "interpreted")
    # the paper's Fig. 5 sensitivity directions are config changes
    ctrl = create_controller("cacc", {"w_TE": 1, "w_CE": 2, "w_CS": 1, "T_p": 5,
                                      "sigma_v": 0.02, "N_t": 2, "variant": "robust"})
    simulate(cstr, ctrl, 0, duration=cstr.dt)
    d = ctrl.describe()
    assert (d["w_TE"], d["w_CE"], d["w_CS"], d["T_p"], d["sigma_v"], d["N_t"]) == (
        1, 2, 1, 5, 0.02, 2)
    assert d["coupling"] == "sequential" and d["carry_best"] is True
    ctrl = create_controller("cacc")
    simulate(quad1, ctrl, 0, duration=quad1.dt)
    assert ctrl.describe()["mode"] == "control_only" and ctrl.needs_true_state
    assert (ctrl.describe()["N"], ctrl.describe()["l_max"]) == (30, 20)
    ctrl = create_controller("cacc")
    simulate(quad2, ctrl, 0, duration=quad2.dt)
    assert ctrl.describe()["stabilizer"] is True and ctrl.describe()["T_p"] == 5


def test_config_errors(cstr):
    with pytest.raises(ConfigError, match="N_t"):
        simulate(cstr, create_controller("cacc", {"N_t": 30}), 0, duration=cstr.dt)
    with pytest.raises(ConfigError, match="no stabilizer"):
        simulate(cstr, create_controller("cacc", {"stabilizer": "on"}), 0, duration=cstr.dt)
    with pytest.raises(ConfigError, match="unknown parameter"):
        create_controller("cacc", {"n_ants": 3})


def test_minimal_is_the_paper_with_the_controls_as_a_walk_from_the_last_input(cstr):
    from nmpcbench.controllers.cacc import VARIANTS

    changed = {k for k, v in VARIANTS["minimal"].items() if VARIANTS["paper"][k] != v}
    assert changed == {"control_init", "control_propagation"}
    assert VARIANTS["minimal"]["control_init"] == VARIANTS["minimal"]["control_propagation"] \
        == "walk"
    n_ants = 400
    ctrl = create_controller("cacc", {"variant": "minimal", "N": n_ants, "l_max": 1, "T_p": 3})
    run = simulate(cstr, ctrl, 0, duration=2 * cstr.dt)
    # after the propagation of step 1 (l_max = 1: the colony is not moved after it), every
    # ant's sequence is a walk of std sigma_v = 0.01 per step from the input applied at step 0:
    # each of the 3 steps' 400 increments has mean 0 and std 0.01 (std error of the std
    # 0.01 / sqrt(800) = 3.5e-4, of the mean 5e-4: the bounds are about 3 of them)
    walks = np.diff(np.hstack([np.full((n_ants, 1), run.u[0, 0]), ctrl.chi[:, ctrl.nx:]]),
                    axis=1)
    assert walks.shape == (n_ants, 3)
    np.testing.assert_allclose(walks.std(axis=0), 0.01, atol=1.1e-3)
    np.testing.assert_allclose(walks.mean(axis=0), 0.0, atol=1.6e-3)
    # the steps are independent draws, not one draw repeated along the sequence
    assert abs(np.corrcoef(walks[:, 0], walks[:, 1])[0, 1]) < 0.2


@pytest.mark.parametrize("inner_loop", ["fused", "numpy"])
@pytest.mark.parametrize("variant", ["paper", "minimal", "robust"])
def test_deterministic_given_the_seed(cstr, variant, inner_loop):
    runs = [simulate(cstr, create_controller("cacc", {"variant": variant,
                                                      "inner_loop": inner_loop}), s,
                     duration=1.0)
            for s in (5, 5, 6)]
    assert np.array_equal(runs[0].u, runs[1].u) and np.array_equal(runs[0].x_hat,
                                                                   runs[1].x_hat)
    assert not np.array_equal(runs[0].u, runs[2].u)


@pytest.mark.parametrize(("name", "case", "variant"), [
    ("cstr", "15min", "paper"), ("cstr", "15min", "robust"), ("cart_spring", "6s", "paper"),
    ("quadrotor", "case1", "paper"), ("quadrotor", "case2", "paper")])
def test_inputs_within_bounds(name, case, variant):
    plant = create_plant(name, case, "uniform")
    run = simulate(plant, create_controller("cacc", {"variant": variant}), 1, duration=1.0)
    finite = np.all(np.isfinite(run.u), axis=1)
    assert run.n_clipped == 0  # the controller clips itself; the simulator never had to
    assert np.all(run.u[finite] >= plant.u_min) and np.all(run.u[finite] <= plant.u_max)


def test_stabilizer_is_added_to_the_colony_control(quad2):
    ctrl = create_controller("cacc")
    run = simulate(quad2, ctrl, 0, duration=0.3)
    u_prev = run.u[-2]
    u_st = np.asarray(quad2.stabilizer(run.x_hat[-1], u_prev)).ravel()
    assert np.allclose(run.u[-1], np.clip(u_st + ctrl.u_plan[0], quad2.u_min, quad2.u_max))


def test_control_only_mode_uses_the_true_state(quad1):
    run = simulate(quad1, create_controller("cacc"), 0, duration=1.0)
    assert np.array_equal(run.x_hat, run.x[:-1])


def test_cstr_robust_tracks_and_estimates(cstr):
    """Robust variant, CSTR 6.5 min: measured success 50/50 seeds (study_cacc.py), RMSE of C
    0.0019-0.0050 mol/l on seeds 0-3 (mean 0.0027) vs 0.0049 for the open-loop prediction from
    x_hat0. Thresholds: every seed a success; mean RMSE of C below 0.8 x the open-loop one."""
    ours, open_loop = [], []
    for seed in range(4):
        run = simulate(cstr, create_controller("cacc", {"variant": "robust"}), seed)
        assert classify(run, cstr) == "success", seed
        ours.append(rmse(run.x[:-1], run.x_hat)[0])
        open_loop.append(_open_loop_rmse(cstr, run)[0])
    assert np.mean(ours) < 0.8 * np.mean(open_loop)


def test_quadrotor_case1_settles_near_the_set_point(quad1):
    """Default (paper) variant, control only: the mean |error| over the last quarter, measured
    on seeds 0-19, was 6.9, 6.5, 3.3 deg on average (roll, pitch, yaw; set points 40, 20, -30
    deg from 0; per-seed std about 3 deg, worst seed 12.6 deg), i.e. it gets there but wobbles
    by a few degrees and misses the plant's 2 deg success band. Threshold: the mean over 8
    seeds below 10 deg on every angle (about 3 standard errors above the 20-seed mean)."""
    tails = [_tail_error(quad1, simulate(quad1, create_controller("cacc"), s))
             for s in range(8)]
    assert np.all(np.mean(tails, axis=0) < 10.0)


def test_control_horizon_holds_the_last_searched_input(cstr):
    """T_c < T_p: the ants carry T_c inputs, the prediction holds the last one; T_c = T_p
    (explicit) is the default bit for bit; T_c outside 1..T_p is refused."""
    base = {"variant": "robust", "T_p": 5, "N": 6, "l_max": 2, "inner_loop": "numpy"}
    ctrl = create_controller("cacc", dict(base, T_c=2))
    simulate(cstr, ctrl, 0, duration=2 * cstr.dt)
    assert ctrl.chi.shape == (6, ctrl.nx + 2) and ctrl.u_plan.shape == (2, 1)
    U = ctrl.loop.ro.U  # the last rollout's inputs (N, T_p, s)
    assert np.array_equal(U[:, :2], ctrl.chi[:, ctrl.nx:].reshape(6, 2, 1))
    assert np.all(U[:, 2:] == U[:, 1:2])
    runs = [simulate(cstr, create_controller("cacc", dict(base, **extra)), 3, duration=0.5)
            for extra in ({}, {"T_c": 5})]
    assert np.array_equal(runs[0].u, runs[1].u) and np.array_equal(runs[0].x_hat,
                                                                   runs[1].x_hat)
    with pytest.raises(ConfigError, match="T_c = 6"):
        simulate(cstr, create_controller("cacc", dict(base, T_c=6)), 0, duration=cstr.dt)


def test_quadrotor_case1_control_horizon_settles_in_the_band(quad1):
    """Robust variant with T_c = 2 (6 searched inputs instead of 24), Table 2's colony:
    measured on seeds 20000-20019 every run a success, median last-quarter max |error| 0.23
    deg per angle (band 2 deg). Threshold: seeds 0-1 succeed."""
    for seed in range(2):
        run = simulate(quad1, create_controller("cacc", {"variant": "robust", "T_c": 2}), seed)
        assert classify(run, quad1) == "success", seed


def test_robust_blocked_is_robust_with_the_automatic_control_horizon(cstr, quad1):
    from nmpcbench.controllers.cacc import VARIANTS
    from nmpcbench.controllers.cacc.defaults import CONTROL_DIMS, control_horizon

    changed = {k for k, v in VARIANTS["robust_blocked"].items() if VARIANTS["robust"][k] != v}
    assert changed == {"T_c"} and VARIANTS["robust_blocked"]["T_c"] == "auto"
    assert all(VARIANTS[v]["T_c"] == "full" for v in ("paper", "minimal", "robust"))
    assert (control_horizon(8, 3), control_horizon(10, 1), control_horizon(4, 1),
            control_horizon(5, 7)) == (2, 6, 4, 1)
    for plant, T_c in ((cstr, CONTROL_DIMS), (quad1, 2)):
        ctrl = create_controller("cacc", {"variant": "robust_blocked"})
        simulate(plant, ctrl, 0, duration=plant.dt)
        assert ctrl.describe()["T_c"] == T_c and ctrl.D == ctrl.nx + T_c * plant.nu


def test_named_estimator_feeds_the_colony_controls(cart):
    """estimator = "ekf": control-only search from the EKF's estimate (the same estimate as the
    EKF alone on the same measurements and inputs); "true" takes the state; "joint" refused."""
    from nmpcbench.core.simulate import controller_rng, make_problem
    from nmpcbench.plugins.registry import create_estimator

    ctrl = create_controller("cacc", {"variant": "robust", "estimator": "ekf"})
    run = simulate(cart, ctrl, 2, duration=2.0)
    d = ctrl.describe()
    assert d["mode"] == "control_only" and d["estimator_used"] == "ekf" and ctrl.nx == 0
    assert not ctrl.needs_true_state
    ekf = create_estimator("ekf", {})
    ekf.build(make_problem(cart, duration=2.0))
    ekf.reset(controller_rng(2))
    u_prev = cart.u0
    for k in range(run.n_steps):
        assert np.allclose(ekf.update(k, run.y[k], u_prev), run.x_hat[k], rtol=1e-12), k
        u_prev = run.u[k]
    true = create_controller("cacc", {"variant": "robust", "estimator": "true"})
    run = simulate(cart, true, 0, duration=1.0)
    assert true.needs_true_state and np.array_equal(run.x_hat, run.x[:-1])
    with pytest.raises(ConfigError, match="control_only"):
        simulate(cart, create_controller("cacc", {"estimator": "pf", "mode": "joint"}), 0,
                 duration=cart.dt)
    with pytest.raises(ConfigError, match="estimator_params"):
        simulate(cart, create_controller("cacc", {"estimator_params": {"n_particles": 9}}), 0,
                 duration=cart.dt)


def test_cli_runs_cacc_unchanged(capsys):
    assert main(["simulate", "--plant", "cstr", "--controller", "cacc", "--case", "15min",
                 "--noise", "uniform", "--duration", "1"]) == 0
    assert "cacc on cstr (15min, uniform noise)" in capsys.readouterr().out


@pytest.mark.slow
def test_cstr_robust_success_rate_over_seeds():
    """Robust variant on the CSTR 15 min staircase, Gaussian noise: measured 50 seeds in
    study_cacc.py (see the closing note); threshold: at least 90 % of 20 seeds succeed."""
    plant = create_plant("cstr", "15min")
    loop = ClosedLoop(plant, create_controller("cacc", {"variant": "robust"}))  # reset per seed
    ok = sum(classify(loop.run(s), plant) == "success" for s in range(20))
    assert ok >= 18


@pytest.mark.slow
def test_beyond_the_cstr_success_rates_over_seeds():
    """Measured on seeds 0-99 (benchmarks/cacc_beyond_cstr.py): quadrotor case 1,
    robust_blocked 100/100 (robust 0/100); cart and spring 16 s, the robust colony's controls
    fed a particle filter 86/100 (its own estimate 16/100). Thresholds on seeds 0-19: at least
    19 quadrotor successes and 14 cart successes (2 binomial standard deviations below 86 %)."""
    quad = create_plant("quadrotor", "case1")
    loop = ClosedLoop(quad, create_controller("cacc", {"variant": "robust_blocked"}))
    ok = sum(classify(loop.run(s), quad) == "success" for s in range(20))
    assert ok >= 19
    cart = create_plant("cart_spring", "16s")
    loop = ClosedLoop(cart, create_controller("cacc", {"variant": "robust", "estimator": "pf"}))
    ok = sum(classify(loop.run(s), cart) == "success" for s in range(20))
    assert ok >= 14


def test_init_box_starts_the_uniform_colony_around_the_estimate():
    import nmpcbench as nb
    from nmpcbench.core.simulate import controller_rng, make_problem

    plant = nb.create_plant("cstr", "6.5min")
    problem = make_problem(plant)
    boxes = {}
    for box in (None, 2.0):
        ctrl = nb.create_controller("cacc", {} if box is None else {"init_box": box})
        ctrl.build(problem)
        ctrl.reset(controller_rng(0))
        ctrl._initialize(controller_rng(0))
        boxes[box] = ctrl.chi[:, :2].copy()
    half = 2.0 * np.sqrt(np.diag(plant.P0))
    lo, hi = plant.x_hat0 - half, plant.x_hat0 + half
    assert np.all(boxes[2.0] >= lo) and np.all(boxes[2.0] <= hi)
    assert boxes[None][:, 0].max() - boxes[None][:, 0].min() > 0.5  # the plausible box: [0, 1]
    # the same uniform draws, mapped to the other box
    u_none = (boxes[None] - plant.x_min) / (plant.x_max - plant.x_min)
    np.testing.assert_allclose((boxes[2.0] - lo) / (hi - lo), u_none, atol=1e-12)
    with pytest.raises(nb.ConfigError, match="init_box"):
        nb.create_controller("cacc", {"init_box": 0.0})
