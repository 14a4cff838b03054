"""The tuning metric (nmpcbench.study.tuning_metric): the band-edge criterion, the
success-aware score's numbers, diverged and errored runs, and a study tuned with it."""

import dataclasses

import numpy as np
import pytest
from tuning_helpers import tiny_study

import nmpcbench as nb
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.outcome import classify
from nmpcbench.core.plant_info import PlantInfo
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant
from nmpcbench.study.tuning import tune_study
from nmpcbench.study.tuning_metric import METRICS, band_edge, candidate_score, describe


def _info(band=(0.1, 0.2), scale=(1.0, 10.0)) -> PlantInfo:
    info = create_plant("cart_spring", "6s").info
    return dataclasses.replace(info, success_band=tuple(band), report_scale=tuple(scale))


def test_the_band_edge_is_the_criterion_of_an_error_on_the_band_at_every_sample():
    t = np.arange(11) * 0.5  # 11 samples, dt 0.5 s
    per_sample = 0.1**2 + (0.2 * 10.0) ** 2  # band times report scale, squared, summed
    edge = band_edge(_info(), t, "sum")
    assert edge["ISE"] == pytest.approx(11 * per_sample, rel=1e-12)
    assert edge["IAE"] == pytest.approx(11 * (0.1 + 2.0), rel=1e-12)
    assert edge["ITSE"] == pytest.approx(t.sum() * per_sample, rel=1e-12)
    assert band_edge(_info(), t, "integral")["ISE"] == pytest.approx(0.5 * 11 * per_sample)
    # a variant's band replaces the plant's; an unbounded state is left out
    assert band_edge(_info(), t, "sum", band=(0.3, np.inf))["ISE"] == pytest.approx(11 * 0.09)
    assert band_edge(_info(), t, "sum", columns=[1])["ISE"] == pytest.approx(11 * 4.0)
    assert np.isnan(band_edge(_info(band=(np.inf, np.inf)), t, "sum")["ISE"])


def _run(outcome="success", ise=1.0, edge=3.0, status="ok"):
    return {"status": status, "outcome": outcome, "metrics": {"ISE": ise},
            "edge": {"ISE": edge}}


def test_success_first_counts_failed_seeds_then_the_squashed_criterion():
    # one success (1 / (1 + 3)) and one off target (3 / (3 + 3)): 1 failure + mean(0.25, 0.5)
    score = candidate_score([_run(), _run("off_target", 3.0)], "success+ISE", 1e9)
    assert score == pytest.approx(1.375, rel=1e-12)
    assert candidate_score([_run(), _run()], "success+ISE", 1e9) == pytest.approx(0.25)
    # a diverged or errored run is a failure whose criterion counts the worst, 1
    diverged = _run("diverged", float("nan"), status="diverged")
    errored = {"status": "error", "outcome": "error", "metrics": {}}
    assert candidate_score([_run(), diverged], "success+ISE", 1e9) == pytest.approx(1.625)
    assert candidate_score([errored, diverged], "success+ISE", 1e9) == pytest.approx(3.0)
    # an ok run whose criterion is non-finite, or whose cell has no band edge, counts 1
    assert candidate_score([_run(ise=np.inf)], "success+ISE", 1e9) == pytest.approx(1.0)
    assert candidate_score([_run(edge=np.nan)], "success+ISE", 1e9) == pytest.approx(1.0)


def test_one_more_failure_always_scores_worse_than_any_criterion():
    clean_but_poor = [_run(ise=1e6), _run(ise=1e6)]
    one_failure_precise = [_run(ise=1e-9), _run("off_target", ise=1e-9)]
    assert (candidate_score(clean_but_poor, "success+ISE", 1e9)
            < candidate_score(one_failure_precise, "success+ISE", 1e9))
    # and ISE alone orders them the other way
    assert (candidate_score(clean_but_poor, "ISE", 1e9)
            > candidate_score(one_failure_precise, "ISE", 1e9))


def test_a_criterion_metric_is_the_mean_with_the_penalty_for_a_diverged_run():
    runs = [_run(ise=2.0), _run("off_target", 4.0),
            _run("diverged", float("nan"), status="diverged")]
    assert candidate_score(runs[:2], "ISE", 1e9) == pytest.approx(3.0)
    assert candidate_score(runs, "ISE", 1e9) == pytest.approx((6.0 + 1e9) / 3)
    assert "ISE" in METRICS and "success+ITAE" in METRICS


def _study(tmp_path, metric):
    return nb.load_study(tiny_study(tmp_path / "tiny.toml", 3.0, metric=metric))


def test_a_study_tuned_success_first_scores_what_its_runs_give(tmp_path):
    study = _study(tmp_path, "success+ISE")
    tuned = tune_study(study, None, workers=1, progress=False)
    (x,) = tuned.tuned
    plant = create_plant("cart_spring", "6s", duration=3.0)
    failed, squashed = 0, []
    for seed in (10000, 10001):
        run = simulate(plant, create_controller("pid", {"ki": 0.5, "estimator": "true",
                                                        **x.params}), seed)
        failed += classify(run, plant) != "success"
        band = np.asarray(plant.success_band) * np.asarray(plant.info.report_scale)
        edge = len(run.t) * float(np.sum(band**2))  # sum convention, the edge by hand
        ise = evaluate(run)["ISE"]
        squashed.append(ise / (ise + edge))
    assert x.value == pytest.approx(failed + np.mean(squashed), rel=1e-9)
    # deterministic: the same study tunes the same parameters, on 1 or 2 workers
    assert tune_study(study, None, workers=2, progress=False).tuned == tuned.tuned


@pytest.mark.parametrize("metric", ["success+ISEE", "success", "ise"])
def test_an_unknown_metric_is_refused_at_load(tmp_path, metric):
    with pytest.raises(ConfigError, match="not a tuning metric"):
        _study(tmp_path, metric)


def test_the_caption_names_the_metric():
    assert describe("ISE") == "mean ISE"
    assert describe("success+ITAE") == "failed seeds first, then ITAE"


def test_the_failed_seeds_read_back_from_a_score():
    """The failed tuning seeds read back from a tuned cell's success+ score (as
    studies/analysis/tuning_generalization.py reports them): also where every seed diverged
    (the second term is 1)."""
    from nmpcbench.study import tuning_metric as mod

    diverged = _run("diverged", float("nan"), status="diverged")
    for runs, failed in (([diverged] * 3, 3), ([_run()] * 3, 0),
                         ([_run(), _run("off_target", 3.0), diverged], 2),
                         ([diverged, diverged, _run()], 2)):
        assert mod.failed_seeds(candidate_score(runs, "success+ISE", 1e9)) == failed, runs
