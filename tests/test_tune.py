"""Tuning by differential evolution: the objective is the closed loop's mean criterion."""

import numpy as np
import pytest

from nmpcbench.cli import main
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant
from nmpcbench.tune import tune


def test_tuned_value_is_the_mean_criterion_of_the_returned_parameters():
    plant = create_plant("cart_spring", "6s")
    res = tune(plant, "pid", {"kp": (0.05, 5.0), "kd": (0.05, 5.0)},
               fixed={"ki": 0.5, "estimator": "true"}, seeds=(0, 1), maxiter=4, popsize=4)
    again = np.mean([evaluate(simulate(plant, create_controller(
        "pid", {"ki": 0.5, "estimator": "true", **res.params}), s))["ISE"] for s in (0, 1)])
    assert res.value == pytest.approx(again, rel=1e-12)
    # no worse than the centre of the (log) box, which DE's first population surrounds
    centre = np.mean([evaluate(simulate(plant, create_controller(
        "pid", {"kp": 0.5, "ki": 0.5, "kd": 0.5, "estimator": "true"}), s))["ISE"]
        for s in (0, 1)])
    assert np.isfinite(centre) and res.value < centre


def test_cli_tune_uses_the_controller_search_box(capsys):
    assert main(["tune", "pid", "--plant", "cart_spring", "--case", "6s", "--budget", "6",
                 "--seeds", "1", "--set", "plant.duration=1.2"]) == 0
    out = capsys.readouterr().out
    assert "best ISE" in out and "kp=" in out and "kd=" in out
    assert "seeds 10000..10000" in out  # apart from every shipped study's seeds
    assert "6 candidates x 1 seeds (tpe)" in out


def test_cli_tune_takes_a_success_aware_metric(capsys):
    assert main(["tune", "pid", "--plant", "cart_spring", "--case", "6s", "--budget", "4",
                 "--seeds", "1", "--metric", "success+ISE", "--set",
                 "plant.duration=1.2"]) == 0
    out = capsys.readouterr().out
    assert "best success+ISE" in out and "kp=" in out


TUNE_PID = ["tune", "pid", "--plant", "cart_spring", "--case", "6s", "--budget", "4",
            "--seeds", "2", "--set", "plant.duration=1.2"]


def test_cli_tune_races_a_success_metric_unless_told_not_to(monkeypatch, capsys):
    import nmpcbench.study.tuning as tuning_mod

    seen = []
    real = tuning_mod.score_run
    monkeypatch.setattr(tuning_mod, "score_run", lambda spec: seen.append(spec.seed) or real(
        spec))
    assert main([*TUNE_PID, "--metric", "success+ISE"]) == 0
    assert ">= 2 candidates x 2 seeds, raced (budget 4 runs)" in capsys.readouterr().out
    seen.clear()
    assert main([*TUNE_PID, "--metric", "success+ISE", "--no-racing"]) == 0
    out = capsys.readouterr().out
    assert "2 candidates x 2 seeds (tpe)" in out and "raced" not in out
    assert sorted(seen) == [10000, 10000, 10001, 10001]  # every seed of every candidate


def test_cli_tune_refuses_racing_a_plain_metric_before_any_run(monkeypatch, capsys):
    import nmpcbench.study.tuning as tuning_mod

    monkeypatch.setattr(tuning_mod, "score_run", lambda spec: pytest.fail("a run was made"))
    assert main([*TUNE_PID, "--racing"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: tune --racing: racing needs a success+ metric (it stops a candidate "
                   "once its failed seeds exceed the best score), not 'ISE'; use --metric "
                   "success+ISE or drop --racing"]


def test_cli_tune_help_names_the_racing_switch(capsys):
    with pytest.raises(SystemExit):
        main(["tune", "--help"])
    assert "--racing, --no-racing" in capsys.readouterr().out


def test_cli_tune_evaluates_on_the_seeds_it_is_given(monkeypatch, capsys):
    # the command is a one-cell study's tuning phase: its runs are the study runner's
    import nmpcbench.study.tuning as tuning_mod

    seen = []
    real = tuning_mod.score_run
    monkeypatch.setattr(tuning_mod, "score_run", lambda spec: seen.append(spec.seed) or real(
        spec))
    assert main(["tune", "pid", "--plant", "cart_spring", "--case", "6s", "--maxiter", "1",
                 "--popsize", "2", "--seeds", "2", "--first-seed", "20000", "--set",
                 "plant.duration=1.2", "--sampler", "de"]) == 0
    # default budget: seeds x popsize x parameters x (maxiter + 1) = 2 x 2 x 3 x 2 runs
    assert set(seen) == {20000, 20001} and len(seen) == 24
    out = capsys.readouterr().out
    assert "seeds 20000..20001" in out and "12 candidates x 2 seeds (de)" in out


def test_cli_tune_without_ranges_for_a_controller_without_a_box(capsys):
    assert main(["tune", "hold", "--plant", "cstr"]) == 2
    assert "--range" in capsys.readouterr().err


def test_cli_tune_refuses_an_unknown_range_key(capsys):
    assert main(["tune", "pid", "--plant", "cstr", "--range", "kpp=1:2"]) == 2
    err = capsys.readouterr().err
    assert "kpp: not a tunable parameter (did you mean 'kp'?)" in err


def test_progress_reports_scipy_evaluation_count_without_re_evaluating(monkeypatch):
    import nmpcbench.tune as tune_mod

    plant = create_plant("cart_spring", "6s", duration=2.0)
    calls = []
    real = tune_mod.simulate
    monkeypatch.setattr(tune_mod, "simulate", lambda *a, **k: calls.append(1) or real(*a, **k))
    seen = []
    res = tune(plant, "pid", {"kp": (0.05, 5.0)}, fixed={"ki": 0.5, "kd": 0.5,
                                                          "estimator": "true"},
               seeds=(0,), maxiter=3, popsize=3, progress=lambda n, v: seen.append((n, v)))
    assert len(calls) == res.n_evaluations  # one simulation per evaluation, none for progress
    assert seen and seen[-1][0] <= res.n_evaluations
    assert [n for n, _ in seen] == sorted(n for n, _ in seen)
    assert all(v >= res.value for _, v in seen)
