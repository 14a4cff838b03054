"""The success test with preview (nmpcbench.core.outcome) and the step-response quantities
(nmpcbench.core.steps), on hand-made trajectories whose answers are known in advance:
a run that moves towards the next set point inside the preview window, analytic first- and
second-order step responses."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem
from nmpcbench.core.outcome import check_windows, classify, windows
from nmpcbench.core.reference import Reference
from nmpcbench.core.steps import aggregate, step_responses
from nmpcbench.plugins.registry import create_plant

DT, BAND = 0.1, 0.05


def _plant(preview=None, values=((0.0,), (1.0,))):
    """Two plateaus of 10 time units each (100 samples), band 0.05, no constraints."""
    ref = Reference((0,), tuple(10.0 * i for i in range(len(values))), values)
    return SimpleNamespace(reference=ref, success_band=(BAND,), constraints=(),
                           failure_modes=(), preview=preview, dt=DT,
                           duration=10.0 * len(values), name="two plateaus")


def _run(x):
    t = np.arange(len(x)) * DT
    return SimpleNamespace(t=t, x=np.asarray(x, float).reshape(-1, 1), status="ok",
                           violation=None)


def _on_target(plant):
    t = np.arange(int(round(plant.duration / DT)) + 1) * DT
    return plant.reference.at(t)[:, 0].copy()


def test_moving_one_sample_early_inside_the_corridor_succeeds_with_preview():
    plant = _plant(preview=5)
    x = _on_target(plant)
    x[99] = 0.5  # one sample before the switch at t = 10 (sample 100): between 0 and 1
    assert classify(_run(x), plant) == "success"
    # the same run without a declared preview: the band holds up to the switch, as before
    assert classify(_run(x), _plant(preview=None)) == "off_target"
    assert classify(_run(x), plant, preview=0) == "off_target"


def test_leaving_the_corridor_in_the_preview_window_fails():
    plant = _plant(preview=5)
    for bad in (1.0 + 1.5 * BAND, -1.5 * BAND):  # past the next set point, or away from it
        x = _on_target(plant)
        x[99] = bad
        assert classify(_run(x), plant) == "off_target", bad
    x = _on_target(plant)
    x[99] = 1.0 + 0.5 * BAND  # the corridor is widened by the band
    assert classify(_run(x), plant) == "success"


def test_preview_window_is_the_last_preview_samples_and_the_band_holds_before_it():
    plant = _plant(preview=5)
    w = windows(np.arange(201) * DT, plant)
    assert np.flatnonzero(w[0].preview).tolist() == [95, 96, 97, 98, 99]
    assert np.flatnonzero(w[0].band).tolist() == list(range(75, 95))  # allowance 75 %
    assert not w[1].preview.any() and np.flatnonzero(w[1].band).tolist() == list(range(175,
                                                                                       201))
    x = _on_target(plant)
    x[94] = 0.5  # one sample before the preview window: still the band's
    assert classify(_run(x), plant) == "off_target"
    x[94] = 0.0
    x[:75] = 0.3  # inside the settling allowance: not checked
    assert classify(_run(x), plant) == "success"


def test_without_preview_the_test_is_the_tail_test_on_every_plateau():
    # today's test: the band over the last tail of each plateau, the final sample included
    plant = _plant(preview=None)
    for tail in (0.25, 0.5, 1.0):
        w = windows(np.arange(201) * DT, plant, tail)
        n = int(round(100 * tail))
        assert np.flatnonzero(w[0].band).tolist() == list(range(100 - n, 100))
        assert np.flatnonzero(w[1].band).tolist() == list(range(200 - n, 201))


def test_a_preview_that_leaves_no_band_window_is_refused():
    check_windows(_plant(preview=24), 0.25)
    with pytest.raises(ConfigError, match="preview = 25 samples leaves plateau 0"):
        check_windows(_plant(preview=25), 0.25)


def test_problem_shows_every_controller_the_declared_preview_only():
    base = create_plant("cstr", "15min")
    plant = create_plant("cstr", "15min", preview=3)
    model = base.discretize()
    full, cut = Problem(base, model, 300), Problem(plant, model, 300)
    k = 95  # the switch to 0.11 is at step 100
    assert np.allclose(full.reference_window(k + 1, 10, now=k)[:, 0],
                       [0.10] * 4 + [0.11] * 6)
    # preview 3: steps up to k + 3 = 98 are shown, the set point there is held beyond
    assert np.allclose(cut.reference_window(k + 1, 10, now=k)[:, 0], [0.10] * 10)
    assert np.allclose(cut.reference_window(98, 5, now=97)[:, 0], [0.10, 0.10, 0.11, 0.11,
                                                                   0.11])
    assert cut.reference_window(97, 1)[0, 0] == pytest.approx(0.10)  # now defaults to k
    with pytest.raises(ConfigError, match="preview"):
        create_plant("cstr", "15min", preview=-1)
    with pytest.raises(ConfigError, match="preview"):
        create_plant("cstr", "15min", preview=2.5)


# ----------------------------------------------------------------------------- steps
def _first_order(t, tau, t0=0.0, y0=0.0, y1=1.0):
    s = np.clip(t - t0, 0.0, None)
    return y1 + (y0 - y1) * np.exp(-s / tau)


def _second_order(t, zeta, wn):
    wd = wn * np.sqrt(1 - zeta**2)
    phi = np.arccos(zeta)
    return 1 - np.exp(-zeta * wn * t) / np.sqrt(1 - zeta**2) * np.sin(wd * t + phi)


def test_first_order_step_settling_rise_and_no_overshoot():
    dt, tau = 1e-3, 0.5
    t = np.arange(0, 10 + dt / 2, dt)
    x = _first_order(t, tau).reshape(-1, 1)
    r = np.ones_like(x)
    band = 0.02
    (s,) = step_responses(t, x, r, band)  # the initial approach from x(0) = 0
    assert s.t_step == 0 and s.start == 0 and s.target == 1
    assert s.settling_time == pytest.approx(-tau * np.log(band), rel=1e-5)
    assert s.rise_time == pytest.approx(tau * np.log(9), rel=1e-5)
    assert s.overshoot_pct == 0


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot_matches_exp_of_minus_zeta_pi(zeta):
    dt, wn = 1e-3, 2.0
    t = np.arange(0, 30, dt)
    x = _second_order(t, zeta, wn).reshape(-1, 1)
    (s,) = step_responses(t, x, np.ones_like(x), 0.02)
    assert s.overshoot_pct == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)),
                                            rel=1e-5)
    # rise time: the two first crossings of the analytic response, found by root finding
    t_peak = np.pi / (wn * np.sqrt(1 - zeta**2))
    t10 = brentq(lambda s_: _second_order(s_, zeta, wn) - 0.1, 1e-9, t_peak)
    t90 = brentq(lambda s_: _second_order(s_, zeta, wn) - 0.9, 1e-9, t_peak)
    assert s.rise_time == pytest.approx(t90 - t10, rel=1e-4)
    # settling: the analytic response is on the band's edge there, and inside it afterwards
    # (the envelope exp(-zeta wn t) / sqrt(1 - zeta^2) bounds the instant from above)
    t_env = -np.log(0.02 * np.sqrt(1 - zeta**2)) / (zeta * wn)
    assert 0 < s.settling_time <= t_env
    assert abs(_second_order(s.settling_time, zeta, wn) - 1) == pytest.approx(0.02, abs=1e-6)
    assert np.all(np.abs(x[t > s.settling_time, 0] - 1) <= 0.02)


def test_staircase_steps_down_and_up_with_preview_window_and_unsettled_step():
    dt, tau = 0.01, 0.3
    t = np.arange(0, 15 + dt / 2, dt)
    r = np.where((t >= 5 - 1e-9) & (t < 10 - 1e-9), 2.0, 1.0).reshape(-1, 1)
    x = np.where(t < 5 - 1e-9, 1.0, np.where(t < 10 - 1e-9, _first_order(t, tau, 5, 1, 2),
                                                 _first_order(t, tau, 10, 2, 1)))
    steps = step_responses(t, x.reshape(-1, 1), r, 0.01)
    assert [(s.t_step, s.start, s.target) for s in steps] == [(5.0, 1.0, 2.0),
                                                                (10.0, 2.0, 1.0)]
    for s in steps:  # a step down is measured like a step up
        assert s.settling_time == pytest.approx(-tau * np.log(0.01), rel=1e-3)
        assert s.rise_time == pytest.approx(tau * np.log(9), rel=1e-3)
        assert s.overshoot_pct == 0
    agg = aggregate(steps)
    assert agg["steps"] == 2 and agg["unsettled_steps"] == 0
    # the last step never settles: NaN settling time, counted
    x2 = x.copy()
    x2[-1] = 1.5
    steps2 = step_responses(t, x2.reshape(-1, 1), r, 0.01)
    assert np.isnan(steps2[1].settling_time) and steps2[0].settling_time == pytest.approx(
        steps[0].settling_time)
    agg2 = aggregate(steps2)
    assert np.isnan(agg2["settling_time"]) and agg2["unsettled_steps"] == 1
    # a response that leaves the first plateau inside the preview window: the settling of the
    # first step ends where the preview starts, the rise of the second starts there
    x3 = x.copy()
    x3[(t >= 9.9 - 1e-9) & (t < 10 - 1e-9)] = 1.5
    steps3 = step_responses(t, x3.reshape(-1, 1), r, 0.01, preview=10)
    assert steps3[0].settling_time == pytest.approx(steps[0].settling_time)
    assert np.isnan(step_responses(t, x3.reshape(-1, 1), r, 0.01)[0].settling_time)


def test_no_step_when_starting_in_the_band_and_overshoot_beyond_the_target():
    t = np.arange(0, 5, 0.1)
    x = np.full((t.size, 1), 1.004)
    assert step_responses(t, x, np.ones_like(x), 0.01) == []
    agg = aggregate([])
    assert agg["steps"] == 0 and np.isnan(agg["settling_time"])
    x = np.concatenate([[0.0, 0.5, 1.0, 1.2, 1.0], np.ones(45)]).reshape(-1, 1)
    (s,) = step_responses(t, x, np.ones_like(x), 0.01)
    assert s.overshoot_pct == pytest.approx(20.0)
    assert s.settling_time == pytest.approx(0.3 + 0.19 / 0.2 * 0.1)  # 1.2 -> 1.0 crosses 1.01
