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


# ----------------------------------------------------------------------------- studies
STUDY = """
[study]
runs = 3
seed = 10000
{study}

[[variant]]
label = "CSTR 15 min"
plant = "cstr"
case = "15min"
{variant}

[[controller]]
label = "PID"
name = "pid"

[[controller]]
label = "steady"
name = "steady"
"""


def _write(tmp_path, study="", variant=""):
    import textwrap

    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(STUDY.format(study=study, variant=variant)))
    return path


def test_a_study_declares_preview_and_allowance_and_reports_step_quantities(tmp_path):
    from nmpcbench.report.tables import blocks, render
    from nmpcbench.study.load import load_study
    from nmpcbench.study.results import load_results
    from nmpcbench.study.runner import run_study

    study = load_study(_write(tmp_path, "preview = 10", "allowance = 0.7"))
    (v,) = study.variants
    assert v.preview == 10 and v.allowance == pytest.approx(0.7)
    run_study(study, tmp_path / "out", workers=1, progress=False)
    res = load_results(tmp_path / "out")
    runs = res.runs
    assert {"effort", "effort_abs", "settling_time", "overshoot_pct", "rise_time", "steps",
            "unsettled_steps"} <= set(runs.columns)
    assert set(runs["steps"]) == {3}  # the initial approach from C(0) = 0.06, two switches
    for rec in res.records:
        assert rec["plant"]["preview"] == 10
        m = rec["metrics"]
        if rec["outcome"] == "success":  # the band held from 70 % of each 5 min plateau on
            assert m["settling_time"] <= 0.7 * 5.0 + 1e-9 and m["unsettled_steps"] == 0
        assert m["effort_abs"] > m["effort"] >= 0
    steady = runs[runs.controller == "steady"]
    # open loop at u_ss: no effort beyond the steady state
    assert np.all(steady["effort"] == 0)
    comp = res.summary.comparisons[0]
    assert comp.preview == 10 and comp.allowance == pytest.approx(0.7)
    cell = comp.cell("PID")
    assert cell.settling_time.mean == pytest.approx(
        float(np.mean(runs[runs.controller == "PID"]["settling_time"])))
    assert cell.stepped == 3 and cell.unsettled == int(
        np.sum(runs[runs.controller == "PID"]["unsettled_steps"] > 0))
    means = blocks(res.summary, comp)[0]
    assert {"settling [min]", "overshoot [%]", "rise [min]", "unsettled n",
            "effort abs [(l/min)²]"} <= set(means.head)
    assert "preview window of 10 samples = 0.5 min" in means.caption
    assert "settling allowance of 70 %" in means.caption
    cells = res.cells
    assert {"settling_time_mean", "effort_abs_mean", "unsettled"} <= set(cells.columns)
    csv_text = render(res.summary, "csv")
    assert "settling_time_mean" in csv_text.splitlines()[0]


@pytest.mark.parametrize("study,variant,match", [
    ("preview = -1", "", r"preview = -1: give the samples of future reference"),
    ("", "preview = 2.5", r"variant\[0\]\.preview"),
    ("allowance = 1.0", "", r"allowance = 1.0: give the settling allowance"),
    ("tail = 0.5\nallowance = 0.5", "", r"give either tail or allowance"),
    ("preview = 30", "", r"preview = 30 samples leaves plateau 0 of cstr without a band window"),
    ("", "preview = 3\noverrides = { preview = 3 }", r"given both as a key and in overrides"),
])
def test_bad_success_options_fail_at_load_with_one_line(tmp_path, capsys, study, variant,
                                                        match):
    import nmpcbench as nb
    from nmpcbench.cli import main

    path = _write(tmp_path, study, variant)
    with pytest.raises(nb.ConfigError, match=match):
        nb.load_study(path)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and str(path) in err[0], err
    assert not out.exists()


def test_without_preview_study_outcomes_and_run_digests_are_unchanged(tmp_path):
    from nmpcbench.study.load import load_study
    from nmpcbench.study.runner import expand

    plain = expand(load_study(_write(tmp_path), build=False))
    legacy = expand(load_study(_write(tmp_path, "tail = 0.25"), build=False))
    explicit = expand(load_study(_write(tmp_path, "allowance = 0.75"), build=False))
    assert [s.hash for s in plain] == [s.hash for s in legacy] == [s.hash for s in explicit]
    assert all(s.tail == 0.25 for s in plain)
    declared = expand(load_study(_write(tmp_path, "preview = 10"), build=False))
    assert all(a.hash != b.hash for a, b in zip(plain, declared, strict=True))


def test_mimo_steps_only_where_a_set_point_changes():
    t = np.arange(0, 10, 0.01)
    r = np.column_stack([np.where(t >= 5 - 1e-9, 1.0, 0.0), np.full(t.size, 2.0)])
    x = np.column_stack([_first_order(t, 0.2, 5, 0, 1), np.full(t.size, 2.0)])
    (s,) = step_responses(t, x, r, [0.01, 0.01])
    assert s.variable == 0 and s.t_step == pytest.approx(5.0)
    assert s.settling_time == pytest.approx(-0.2 * np.log(0.01), rel=1e-3)
    x[:, 1] = 2.5  # the second starts outside its band: its initial approach is a step
    steps = step_responses(t, x, r, [0.01, 0.01])
    assert [(st.variable, st.t_step) for st in steps] == [(1, 0.0), (0, 5.0)]
    assert np.isnan(steps[0].settling_time) and aggregate(steps)["unsettled_steps"] == 1
