"""Defaults on plants the project has never seen (tests/plants_testonly.py: a lightly damped
oscillator, an inverted pendulum, an unstable process at 1e3 K): LQR's gain
respects the input bounds, the PID rule stays within saturation, CACC falls back to a filter
where its own estimate cannot see every state, and a default that saturates warns.

Closed-loop checks run few seeds of the test-only plants (held-out seeds 10000..); the success
counts over more seeds are benchmarks/defaults_any_plant.py's.
"""

import textwrap

import numpy as np
import pytest
from bad_input_helpers import assert_refused_at_load
from plant_helpers import readme_tank
from plants_testonly import TESTONLY, hot_process, inverted_pendulum, oscillator

from nmpcbench.controllers.cacc.config import Config as CaccConfig
from nmpcbench.controllers.cacc.config import resolve
from nmpcbench.controllers.cacc.defaults import (
    FALLBACK_ESTIMATOR,
    L_MAX,
    NOISE_SPREAD_BANDS,
    SIGMA_V_BANDS,
    SIGMA_V_FRACTION,
    T_P_INTEGRATING,
    T_P_MAX,
    band_sensitivity,
    control_horizon,
    noise_spread,
    window_rank,
)
from nmpcbench.controllers.linearization import (
    integrating,
    linearize,
    operating_point,
    plant_horizon,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, make_problem
from nmpcbench.plugins.registry import create_controller, create_plant
from nmpcbench.study.default_check import cell_warning, saturation


@pytest.fixture(scope="module", params=sorted(TESTONLY))
def plant(request):
    return TESTONLY[request.param]()


def test_the_testonly_plants_are_hard_in_the_ways_intended():
    for make in (oscillator, inverted_pendulum, hot_process):
        p = make()
        lam = np.linalg.eigvals(linearize(p, *operating_point(p, np.array(
            p.reference.values[0])))[0])
        assert p.ny < p.n  # a state is not measured
        # unstable, or lightly damped (damping ratio < 0.1)
        assert lam.real.max() > 0 or np.min(-lam.real / np.abs(lam)) < 0.1, (p.name, lam)
    assert hot_process().x0[0] > 900  # states of order 1e3


def _first_demand(K, plant):
    x_ss = operating_point(plant, np.asarray(plant.reference.values[0]))[0]
    return np.abs(K @ (plant.x_hat0 - x_ss))


def test_lqr_default_gain_respects_the_input_range(plant):
    lqr = create_controller("lqr")
    lqr.build(make_problem(plant))
    (design,) = lqr.describe()["designs"]
    K = np.asarray(design["K"])
    span = plant.u_max - plant.u_min
    assert design["fits"] and np.all(_first_demand(K, plant) <= span * (1 + 1e-9))
    off = create_controller("lqr", {"r_fit": "off"})
    off.build(make_problem(plant))
    K_off = np.asarray(off.describe()["designs"][0]["K"])
    if design["r_factor"] > 1:  # the fit acted: r = 1 asked for more than the range
        assert np.any(_first_demand(K_off, plant) > span)
        # the last doubling before it was still too aggressive: the smallest fitting factor
        half = create_controller("lqr", {"r": design["r_factor"] / 2, "r_fit": "off"})
        half.build(make_problem(plant))
        assert np.any(_first_demand(np.asarray(half.describe()["designs"][0]["K"]), plant)
                      > span)
    else:
        np.testing.assert_allclose(K, K_off)


def test_lqr_fit_is_off_with_an_explicit_r_and_on_the_papers_plants():
    osc = oscillator()
    given = create_controller("lqr", {"r": 1.0})
    given.build(make_problem(osc))
    assert given.describe()["r_fit_used"] is False
    assert given.describe()["designs"][0]["r_factor"] == 1.0
    cstr = create_controller("lqr")
    cstr.build(make_problem(create_plant("cstr", "6.5min")))
    assert cstr.describe()["r_fit_used"] is False  # the paper's plants keep r = 1


def test_lqr_on_the_oscillator_no_longer_limit_cycles():
    osc = oscillator()
    for params, expected in (({"r_fit": "off"}, "off_target"), ({}, "success")):
        loop = ClosedLoop(osc, create_controller("lqr", params))
        for seed in (10000, 10001):
            run = loop.run(seed)
            assert classify(run, osc) == expected, (params, seed)
            sat = saturation(run.u, osc.u_min, osc.u_max)
            # r = 1 saturates in nearly every step (a limit cycle at the bounds); the fit does not
            assert (sat["steps"] / sat["of"] > 0.5) == ("r_fit" in params)


def test_pid_rule_stays_within_saturation(plant):
    pid = create_controller("pid")
    pid.build(make_problem(plant))  # the build checks the linearized closed loop's stability
    (loop,) = pid.describe()["rule"]
    e0 = loop["initial_error"]
    assert e0 == pytest.approx(abs(plant.reference.values[0][0] - plant.x_hat0[0]))
    span = float(plant.u_max[0] - plant.u_min[0])
    floor = 0.1 / plant.dt  # RULE_MIN_RATE / dt: the rate is never lowered below it
    assert abs(pid.kp[0]) * e0 <= span * (1 + 1e-9) or loop["rate"] == pytest.approx(floor)
    if plant.name == "oscillator":  # w = sqrt((a0 + d) / 3), d = 4 / 1.2, a0 = 4
        assert loop["limited_by_input_range"]
        assert loop["rate"] == pytest.approx(np.sqrt((4 + 4 / 1.2) / 3), rel=1e-6)
        assert pid.kp[0] * e0 == pytest.approx(span, rel=1e-6)


def test_pid_defaults_regulate_the_testonly_plants(plant):
    loop = ClosedLoop(plant, create_controller("pid"))
    assert [classify(loop.run(s), plant) for s in (10000, 10001)] == ["success"] * 2


def test_cacc_falls_back_where_its_window_does_not_see_every_state(plant):
    assert window_rank(plant, plant.dt) == 1 < plant.n  # one measurement, two states
    st = resolve(CaccConfig(), plant)
    assert st.estimator == FALLBACK_ESTIMATOR == "ekf" and st.mode == "control_only"
    assert st.estimator_choice.startswith("fallback: the colony's 1-sample innovation sees 1 "
                                          "of 2 states")
    forced = resolve(CaccConfig(estimator="colony"), plant)  # the colony's estimate, asked for
    assert (forced.estimator, forced.mode, forced.estimator_choice) == ("colony", "joint",
                                                                        "given")
    joint = resolve(CaccConfig(mode="joint"), plant)
    assert joint.estimator == "colony" and joint.estimator_choice == "mode = 'joint'"


def test_cacc_keeps_its_colony_where_it_sees_every_state_and_on_the_papers_plants():
    tank = readme_tank()  # the level is measured: the one-sample window sees the state
    st = resolve(CaccConfig(), tank)
    assert st.estimator == "colony" and st.mode == "joint" and "sees all 1" in \
        st.estimator_choice
    for name, case in (("cstr", "6.5min"), ("cart_spring", "6s"), ("quadrotor", "case2")):
        p = create_plant(name, case)
        st = resolve(CaccConfig(), p)
        assert (st.estimator, st.estimator_choice) == ("colony", "the paper's problem")


def test_cacc_records_its_estimator_choice():
    cacc = create_controller("cacc", {"variant": "robust", "eval_path": "interpreted",
                                      "inner_loop": "numpy"})
    cacc.build(make_problem(oscillator()))
    d = cacc.describe()
    assert d["estimator"] == "ekf" and d["estimator_used"] == "ekf"
    assert d["estimator_choice"].startswith("fallback")


def test_a_saturating_default_warns_on_the_testonly_oscillator():
    osc = oscillator()
    recs = []  # the records a study would hold for the old default (r = 1) and the new one
    for label, params in (("LQR r=1", {"r_fit": "off"}), ("LQR", {})):
        loop = ClosedLoop(osc, create_controller("lqr", params))
        run = loop.run(10000)
        recs.append({"variant": "oscillator", "controller": label, "controller_name": "lqr",
                     "params": {"estimator": "ekf"}, "outcome": classify(run, osc),
                     "saturation": saturation(run.u, osc.u_min, osc.u_max)})
    line = cell_warning([recs[0]])
    assert line is not None and "LQR r=1 on oscillator" in line and "failed 1 of 1" in line
    assert cell_warning([recs[1]]) is None


def test_cacc_walk_moves_a_controlled_state_at_most_one_band_over_the_horizon(plant):
    st = resolve(CaccConfig(), plant)
    per_band = band_sensitivity(plant, plant.dt, st.T_p)
    sigma = np.asarray(st.sigma_v, dtype=float)
    span = plant.u_max - plant.u_min
    assert np.all(sigma <= SIGMA_V_FRACTION * span * (1 + 1e-12))
    assert np.all(sigma * per_band <= SIGMA_V_BANDS * (1 + 1e-9))
    # on every test-only plant the band binds, not the range: a step of the walk held over the
    # horizon moves the controlled state exactly SIGMA_V_BANDS bands
    assert np.allclose(sigma * per_band, SIGMA_V_BANDS, rtol=1e-9)
    # the linearization's step response, by hand for the hot process: one kW held for T_p
    # steps cools the temperature by more than a band, so sigma_v is far below 5 % of 400 kW
    if plant.name == "hot_process":
        assert 0.5 < sigma[0] < 2.0 < SIGMA_V_FRACTION * span[0]


def test_band_sensitivity_is_the_models_step_response_in_bands(plant):
    """Independent of the Jacobians: a small input step held over T_p samples, propagated by
    finite differences of the discrete model about (x_hat0, u0), dx(k+1) = F(x_hat0 + dx(k),
    u0 + du) - F(x_hat0, u0), in bands of the controlled states."""
    T_p, du = 16, 1e-6 * float(plant.u_max[0] - plant.u_min[0])
    model, idx = plant.discretize(plant.dt), list(plant.reference.indices)
    w0 = np.zeros(model.nw)
    F0 = np.asarray(model.F(plant.x_hat0, plant.u0, w0), dtype=float).ravel()
    dx, worst = np.zeros(plant.n), 0.0
    for _ in range(T_p):
        dx = np.asarray(model.F(plant.x_hat0 + dx, plant.u0 + du, w0), dtype=float).ravel() - F0
        worst = max(worst, float(np.max(np.abs(dx[idx]) / np.asarray(plant.success_band))))
    assert band_sensitivity(plant, plant.dt, T_p)[0] == pytest.approx(worst / du, rel=1e-3)


def test_cacc_blocks_the_controls_on_plants_without_a_table2_row(plant):
    for variant in ("paper", "minimal", "robust", "robust_blocked"):
        st = resolve(CaccConfig(variant=variant), plant)
        assert st.T_c == control_horizon(st.T_p, plant.nu) < st.T_p
        assert st.l_max == L_MAX == 20
        assert st.defaults_source.startswith("derived from the plant")
    assert resolve(CaccConfig(variant="paper", T_c="full"), plant).T_c == st.T_p  # given wins


def test_cacc_keeps_table2_and_the_variants_horizons_on_the_papers_plants():
    cstr = create_plant("cstr", "6.5min")
    for variant, T_c in (("paper", 10), ("minimal", 10), ("robust", 10), ("robust_blocked", 6)):
        st = resolve(CaccConfig(variant=variant), cstr)
        assert (st.T_p, st.T_c, st.sigma_v, st.l_max) == (10, T_c, 0.01, 10)
        assert st.defaults_source == "Table 2 (the paper's problem)"


def test_cacc_derives_a_long_horizon_where_the_plant_integrates_and_says_where_it_caps():
    cart = create_plant("cart_pole", "stabilize")  # the cart: a double integrator
    assert integrating(cart) and not any(integrating(make()) for make in TESTONLY.values())
    st = resolve(CaccConfig(), cart)
    assert st.T_p == T_P_INTEGRATING == plant_horizon(cart, cart.dt) == 40
    assert "the plant integrates" in st.defaults_source
    hot = resolve(CaccConfig(), hot_process())  # a 39-step plant horizon, capped at 16
    assert hot.T_p == T_P_MAX and (f"capped at {T_P_MAX} of the plant's 39-step horizon"
                                   in hot.defaults_source)
    assert "capped" not in resolve(CaccConfig(), inverted_pendulum()).defaults_source


def test_cacc_defaults_source_names_only_what_was_derived():
    """Given T_p, T_c and sigma_v, the note does not claim the derived ones (16 steps, the cap,
    'auto') that the settings do not use; what is left out is still named."""
    st = resolve(CaccConfig(T_p=30, T_c=3, sigma_v=0.5), hot_process())
    assert (st.T_p, st.T_c) == (30, 3)
    note = st.defaults_source
    assert note.startswith("derived from the plant")
    assert "T_p = " not in note and "capped" not in note and "T_c = " not in note
    assert "sigma_v" not in note and f"l_max = {L_MAX}" in note
    full = resolve(CaccConfig(), hot_process()).defaults_source
    assert f"T_p = {T_P_MAX} steps" in full and "T_c = 'auto'" in full and "sigma_v" in full


def test_cacc_derived_walk_and_colony_follow_the_given_horizon(plant):
    """With T_p given and sigma_v, N left out, the walk moves a controlled state one band over
    the T_p that runs (not the derived one), the colony counts that T_p's inputs, and the note
    says so."""
    derived = resolve(CaccConfig(), plant)
    T_p = 2 * derived.T_p + 3  # longer than every derived horizon, within every run
    st = resolve(CaccConfig(T_p=T_p), plant)
    assert st.T_p == T_p and st.mode == "control_only"  # the EKF fallback on every test plant
    sigma = np.asarray(st.sigma_v, dtype=float)
    assert np.allclose(sigma * band_sensitivity(plant, plant.dt, T_p), SIGMA_V_BANDS,
                       rtol=1e-9)  # the derived T_p's walk differs where the response grows
    assert st.N == min(max(2 * T_p * plant.nu, 20), 100) != derived.N
    note = st.defaults_source
    assert f"over T_p (the given T_p, {T_p} steps)" in note and "T_p = " not in note
    assert f"{derived.T_p} steps" not in note and "N = 2 (n + T_p s) ants" in note


def test_cacc_refuses_a_horizon_over_the_build_budget_before_deriving_from_it(monkeypatch):
    import nmpcbench.controllers.cacc.config as config

    tank = create_plant("quadruple_tank", "minphase")
    # T_p = 1e9 would loop 1e9 steps in the walk's and the noise's rules if they ran first
    for name in ("plant_parameters", "prediction_noise", "derivation_note"):
        monkeypatch.setattr(config, name, lambda *a, **k: pytest.fail("derived before checked"))
    with pytest.raises(ConfigError, match=r"^cacc: T_p = 1000000000 would build its colony's "
                       r"rollout in about .* GB .*build budget; give a horizon of at most \d+ "
                       r"steps$"):
        resolve(CaccConfig(variant="minimal", T_p=10**9), tank)
    monkeypatch.undo()
    # the budget is the model's the colony is built with: 10000 Euler steps fit, not 4 x RK4
    long = CaccConfig(T_p=10_000, eval_path="interpreted", N=20, sigma_v=0.1)
    assert resolve(long, tank).T_p == 10_000
    with pytest.raises(ConfigError, match="build budget; give a horizon of at most 4504 steps"):
        resolve(long, tank, problem=make_problem(tank, model=tank.discretize(None, "rk4", 4)))


def test_a_study_with_a_cacc_horizon_over_the_build_budget_is_refused_at_load(tmp_path,
                                                                              capsys):
    path = tmp_path / "long.toml"
    path.write_text(textwrap.dedent("""
        [study]
        runs = 1
        [[variant]]
        plant = "quadruple_tank"
        case = "minphase"
        [[controller]]
        name = "cacc"
        params = { variant = "minimal", T_p = 100000000 }
    """))
    assert_refused_at_load(path, tmp_path / "out", capsys,
                           r"T_p = 100000000 would build its colony's rollout .* build budget")


def test_cacc_drops_the_prediction_noise_where_it_alone_spreads_the_state_over_the_band(plant):
    st = resolve(CaccConfig(variant="paper"), plant)
    spread = noise_spread(plant, plant.dt, st.T_p)
    assert st.prediction_noise == (spread <= NOISE_SPREAD_BANDS)
    assert f"prediction noise {'on' if st.prediction_noise else 'off'}" in st.defaults_source
    # the hot process: 0.5 K per sample on an unstable temperature, a 2 K band
    assert (plant.name == "hot_process") == (not st.prediction_noise)
    if plant.name == "hot_process":  # about one band (1.06), the others at most 0.21
        assert 0.9 < spread < 1.3
    # given, and in the variants without prediction noise, the preset stays
    assert resolve(CaccConfig(variant="paper", prediction_noise=True), plant).prediction_noise
    assert not resolve(CaccConfig(variant="robust"), plant).prediction_noise
    assert "prediction noise" not in resolve(CaccConfig(variant="robust"), plant).defaults_source


def test_cacc_keeps_the_prediction_noise_on_the_papers_plants():
    for name, case in (("cstr", "6.5min"), ("cart_spring", "6s")):
        assert resolve(CaccConfig(variant="paper"), create_plant(name, case)).prediction_noise
