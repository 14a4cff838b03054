"""EKF, UKF and particle filter: consistency, batching, uniform noise, determinism.

Consistency thresholds were measured on open-loop runs at the constant input u0 (seeds 0-5,
fraction of samples from step 1 with |x - x_hat| <= 3 sqrt(P_ii)): CSTR Gaussian EKF/UKF 1.0,
PF >= 0.977; CSTR uniform EKF/UKF >= 0.984; quadrotor case 2 EKF/UKF 1.0, PF >= 0.95 (with the
default roughening 0.5: >= 0.99); cart and spring 16 s UKF >= 0.97 and PF >= 0.92, while the
EKF reaches only 0.36-0.46 (its linearization of the weak, stiffening spring is overconfident:
a known limitation, asserted below so that a change is noticed). A consistent filter should
stay above ~0.99; the thresholds leave margin for seed-to-seed spread.
"""

import numpy as np
import pytest
from estimation_helpers import run_estimator, within_3sigma

from nmpcbench.compute.codegen import Buffered
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import controller_rng, make_problem
from nmpcbench.plugins.registry import create_estimator, create_plant

SEEDS = range(3)


@pytest.mark.parametrize("name,case,noise,est,threshold", [
    ("cstr", "6.5min", "gaussian", "ekf", 0.97),
    ("cstr", "6.5min", "gaussian", "ukf", 0.97),
    ("cstr", "6.5min", "gaussian", "pf", 0.95),
    ("cstr", "6.5min", "uniform", "ekf", 0.95),
    ("quadrotor", "case2", "gaussian", "ekf", 0.97),
    ("quadrotor", "case2", "gaussian", "ukf", 0.97),
    ("quadrotor", "case2", "gaussian", "pf", 0.93),
    ("cart_spring", "16s", "gaussian", "ukf", 0.93),
    ("cart_spring", "16s", "gaussian", "pf", 0.88),
])
def test_estimate_error_within_predicted_std(name, case, noise, est, threshold):
    plant = create_plant(name, case, noise)
    for seed in SEEDS:
        X, Xh, Pd, _ = run_estimator(plant, est, seed=seed)
        assert np.all(within_3sigma(X, Xh, Pd) >= threshold), (est, seed)


def test_ekf_is_overconfident_on_the_cart_where_pf_and_ukf_are_not():
    plant = create_plant("cart_spring", "16s")
    frac = {e: np.mean([within_3sigma(*run_estimator(plant, e, seed=s)[:3]).min()
                        for s in SEEDS]) for e in ("ekf", "ukf", "pf")}
    assert frac["ekf"] < 0.9 < min(frac["ukf"], frac["pf"])


def test_cstr_concentration_converges_for_every_filter(cstr):
    # C is unmeasured and starts 0.02 mol/l off; after 2 min the error is below 5e-4 mol/l
    # (measured: RMSE 5e-5 .. 6e-5 mol/l over the run from step 20 for all three)
    for est in ("ekf", "ukf", "pf"):
        X, Xh, _, _ = run_estimator(cstr, est, seed=1)
        assert np.max(np.abs(X[40:, 0] - Xh[40:, 0])) < 5e-4, est


def test_pf_uses_the_uniform_likelihood_and_beats_the_gaussian_filters_there():
    plant = create_plant("cstr", "6.5min", "uniform")
    rmse = {}
    for label, est, params in (("ekf", "ekf", {}), ("pf", "pf", {}),
                               ("pf_gauss", "pf", {"likelihood": "gaussian"})):
        errs = []
        for seed in SEEDS:
            X, Xh, _, e = run_estimator(plant, est, params, seed)
            errs.append(np.sqrt(np.mean((X[20:, 0] - Xh[20:, 0]) ** 2)))
        rmse[label] = np.mean(errs)
        if label == "pf":
            assert e._uniform and e.n_resampled > 0
    # measured (seeds 0-5): PF uniform 2.5e-5, PF Gaussian-likelihood 5.0e-5, EKF 4.7e-5 mol/l
    assert rmse["pf"] < 0.8 * min(rmse["ekf"], rmse["pf_gauss"])


def test_pf_propagation_is_one_batched_call_equal_to_the_model(cstr):
    problem = make_problem(cstr)
    pf = create_estimator("pf", {"n_particles": 64})
    pf.build(problem)
    pf.reset(controller_rng(0))
    rng = np.random.default_rng(5)
    X = pf.X.copy()
    W = rng.standard_normal((cstr.nw, 64))
    Xn, Y = pf._propagate.call(X, cstr.u0, W)
    expect = problem.model.step_batch(X.T, cstr.u0, W.T)
    np.testing.assert_allclose(Xn, expect.T, rtol=1e-12)
    np.testing.assert_allclose(Y, problem.model.measure_batch(expect).T, rtol=1e-12)


def test_pf_is_deterministic_and_leaves_the_global_rng_alone(cstr):
    state = np.random.get_state()[1].copy()  # noqa: NPY002 (checking it is untouched)
    a = run_estimator(cstr, "pf", seed=3)[1]
    b = run_estimator(cstr, "pf", seed=3)[1]
    np.testing.assert_array_equal(a, b)
    assert np.array_equal(np.random.get_state()[1], state)  # noqa: NPY002


@pytest.mark.parametrize("resampler", ["systematic", "stratified", "residual", "multinomial"])
def test_pf_resamplers(cstr, resampler):
    X, Xh, _, e = run_estimator(cstr, "pf", {"resampler": resampler, "n_particles": 200},
                                seed=0, n_steps=60)
    assert e.n_resampled > 0 and np.max(np.abs(X[40:, 0] - Xh[40:, 0])) < 2e-3


def test_pf_rejects_noise_free_measurements(quad1):
    problem = make_problem(quad1)
    with pytest.raises(ConfigError, match="estimator 'true'"):
        create_estimator("pf").build(problem)


def test_buffered_function_matches_a_plain_call(quad2):
    model = quad2.discretize()
    f = model.F_jac
    bf = Buffered(f)
    x, u, w = np.linspace(0.1, 0.6, 6), np.array([0.1, -0.2, 0.05]), np.zeros(3)
    for got, ref in zip(bf.call(x, u, w), f(x, u, w), strict=True):
        np.testing.assert_allclose(got, np.asarray(ref).reshape(got.shape), rtol=1e-14)


@pytest.mark.parametrize("name,case", [("cstr", "6.5min"), ("quadrotor", "case2"),
                                       ("cart_spring", "16s")])
def test_ekf_equals_filterpys_extended_kalman_filter(name, case):
    """The compiled EKF step is filterpy's ExtendedKalmanFilter (predict on the model's
    Jacobians, Joseph-form update) to rounding, on an open-loop run with noise."""
    from filterpy.kalman import ExtendedKalmanFilter

    from nmpcbench.core.simulate import noise_realization

    plant = create_plant(name, case)
    problem = make_problem(plant)
    model = problem.model
    est = create_estimator("ekf", {"q_floor": 1e-8})
    est.build(problem)
    est.reset(controller_rng(0))
    kf = ExtendedKalmanFilter(dim_x=model.n, dim_z=model.ny)
    kf.x, kf.P, kf.R = plant.x_hat0.reshape(-1, 1).copy(), plant.P0.copy(), model.R
    Sw, w0 = plant.process_noise.cov, np.zeros(model.nw)
    W, V = noise_realization(plant, 0, 60)
    x, u = plant.x0.copy(), plant.u0
    for k in range(60):
        y = model.measure(x, V[k])
        if k > 0:
            A, _, Gw = (np.asarray(j) for j in model.F_jac(kf.x, u, w0))
            kf.x = np.asarray(model.F(kf.x, u, w0)).reshape(-1, 1)
            kf.P = A @ kf.P @ A.T + Gw @ Sw @ Gw.T + 1e-8 * np.eye(model.n)
        C = np.asarray(model.H_jac(kf.x))
        hx = np.asarray(model.H(kf.x, np.zeros(model.ny))).reshape(-1, 1)
        kf.update(y.reshape(-1, 1), HJacobian=lambda _x, C=C: C, Hx=lambda _x, hx=hx: hx)
        x_hat = est.update(k, y, u)
        np.testing.assert_allclose(x_hat, kf.x.ravel(), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(est.P, kf.P, rtol=1e-8, atol=1e-14 * np.abs(kf.P).max())
        x = model.step(x, u, W[k])
