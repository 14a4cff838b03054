"""Exact racing of tuning candidates (``[study.tuning] racing``): the same best candidate as
evaluating every seed of the same candidates, fewer runs for them, the budget counted in runs
made, the same tuned parameters on 1 and 2 workers, and what tuned.toml, the captions and the
DataFrames say."""

import math
import tomllib

import numpy as np
import pytest
from tuning_helpers import tiny_study

import nmpcbench as nb
from nmpcbench.study import tuning as tuning_mod
from nmpcbench.study.tuning import TUNED_FILE, tune_study
from nmpcbench.study.tuning_metric import candidate_score
from nmpcbench.study.tuning_race import Race

SEEDS = list(range(10000, 10005))


def _tiny(tmp_path, name="tiny", **tuning):
    """The tiny PID study on 5 tuning seeds with a band some candidates hold on some seeds
    (2 s, 0.5 m: both successes and failures among the candidates)."""
    keys = {"seeds": SEEDS, "metric": "success+ISE", "budget": 40, "batch": 4, **tuning}
    return nb.load_study(tiny_study(tmp_path / f"{name}.toml", 2.0, band=0.5, **keys))


def _fake_run(rng_seed):
    """A deterministic synthetic run: each (candidate, seed) fails with the candidate's own
    probability, its ISE and band edge drawn from the pair."""
    def run(triples):
        out = []
        for p, _j, seed in triples:
            rng = np.random.default_rng([rng_seed, int(p["id"]), seed])
            ok = rng.random() > p["fail"]
            out.append({"status": "ok", "outcome": "success" if ok else "off_target",
                        "metrics": {"ISE": float(rng.exponential())},
                        "edge": {"ISE": float(rng.uniform(0.5, 2.0))}})
        return out
    return run


@pytest.mark.parametrize("rng_seed", range(40))
def test_racing_keeps_the_best_of_the_same_candidates_and_runs_fewer(rng_seed):
    """On random outcomes: raced batch by batch, the first candidate with the lowest score is
    the one every seed of every candidate gives, with its exact score; a stopped candidate
    scores above it; runs are saved where an incumbent exists."""
    rng = np.random.default_rng(rng_seed)
    cands = [{"id": i, "fail": float(rng.choice([0.0, 0.1, 0.3, 0.6, 0.9]))}
             for i in range(24)]
    run = _fake_run(rng_seed)
    full = [candidate_score(run([(c, 0, s) for s in SEEDS]), "success+ISE", 1e9)
            for c in cands]
    race = Race(run, SEEDS, budget=10**6, metric="success+ISE", penalty=1e9)
    raced = []
    for start in range(0, len(cands), 4):
        raced += race(cands[start:start + 4])
    best = int(np.argmin(full))
    assert int(np.argmin(raced)) == best and raced[best] == full[best]
    for f, r in zip(full, raced, strict=True):
        assert r == f or r > full[best]  # complete (exact) or stopped above the best
    assert race.runs + race.pruned_runs == len(cands) * len(SEEDS)
    assert race.pruned_runs > 0 and race.pruned >= sum(r != f for f, r in zip(full, raced,
                                                                             strict=True))


def test_a_stopped_candidate_could_not_have_won():
    """Incumbent 0.4 (no failure): a candidate failing its first seed is stopped after it;
    one succeeding runs on."""
    run = _fake_run(0)
    race = Race(run, SEEDS, budget=100, metric="success+ISE", penalty=1e9)
    first = race([{"id": 0, "fail": 0.0}])
    assert race.runs == 5 and first[0] < 1.0
    hopeless, good = {"id": 1, "fail": 1.0}, {"id": 2, "fail": 0.0}
    values = race([hopeless, good])
    assert values[0] == candidate_score(run([(hopeless, 0, SEEDS[0])]), "success+ISE", 1e9)
    assert values[0] > 1.0 > values[1]
    assert race.runs == 5 + 1 + 5 and race.pruned == 1 and race.pruned_runs == 4
    assert race.room() == (100 - 11) // 5


def test_racing_needs_a_success_metric():
    with pytest.raises(ValueError, match="success"):
        Race(_fake_run(0), SEEDS, budget=10, metric="ISE", penalty=1e9)


def test_the_tiny_study_raced_finds_the_best_of_its_candidates_in_fewer_runs(tmp_path):
    """Sobol's candidates do not depend on the scores: raced, the budget of 40 runs buys more
    candidates; evaluating every seed of those same candidates (budget candidates x 5) gives
    the same best parameters and score, in more runs."""
    (raced,) = tune_study(_tiny(tmp_path, "raced", sampler="sobol", racing=True), None,
                          workers=1, progress=False).tuned
    assert raced.pruned > 0 and raced.candidates > 40 // 5
    assert raced.runs + raced.pruned_runs == raced.candidates * 5
    assert 40 - 5 < raced.runs <= 40  # the budget counts the runs made
    full_study = _tiny(tmp_path, "full", sampler="sobol", racing=False,
                       budget=raced.candidates * 5)
    (full,) = tune_study(full_study, None, workers=1, progress=False).tuned
    assert full.candidates == raced.candidates and full.pruned == 0
    assert full.runs == raced.candidates * 5 > raced.runs
    assert (full.params, full.value) == (raced.params, raced.value)


@pytest.mark.parametrize("sampler", ["de", "tpe"])
def test_raced_tuning_is_the_same_on_one_and_two_workers(tmp_path, sampler):
    """DE's generations are cut where the room ends and continued as runs are saved."""
    study = _tiny(tmp_path, sampler=sampler, budget=60)
    assert study.tuning.racing  # the default for a success+ metric
    serial = tune_study(study, None, workers=1, progress=False).tuned
    parallel = tune_study(study, None, workers=2, progress=False).tuned
    assert serial == parallel and serial[0].pruned > 0


def test_racing_defaults_and_its_hash(tmp_path):
    """On by default for success+ metrics, off for a plain criterion (whose cells keep the
    hash they had before racing existed: no racing key in the basis); racing = false
    switches it off."""
    assert _tiny(tmp_path, "a").tuning.racing
    assert not _tiny(tmp_path, "b", racing=False).tuning.racing
    plain = _tiny(tmp_path, "c", metric="ISE")
    assert not plain.tuning.racing
    basis = tuning_mod.cell_basis(plain, plain.variants[0], "PID", None)
    assert "racing" not in basis["tuning"]
    raced = _tiny(tmp_path, "d")
    assert tuning_mod.cell_basis(raced, raced.variants[0], "PID", None)["tuning"]["racing"]


def test_racing_is_recorded_in_tuned_toml_captions_and_frames(tmp_path):
    study = _tiny(tmp_path, sampler="sobol")
    out = tmp_path / "out"
    res = nb.run_study(study, out, workers=1, progress=False)
    data = tomllib.loads((out / TUNED_FILE).read_text())
    (cell,) = data["cell"]
    (x,) = res.study.tuned
    assert data["racing"] is True
    assert (cell["candidates"], cell["runs"], cell["pruned"], cell["pruned_runs"]) == (
        x.candidates, x.runs, x.pruned, x.pruned_runs)
    assert cell["pruned_runs"] > 0 and cell["runs"] <= 40
    c = res.summary.comparisons[0].cells[0]
    assert (c.tuned_candidates, c.tuned_pruned_runs) == (x.candidates, x.pruned_runs)
    assert res.cells.loc[0, "tuned_candidates"] == x.candidates
    from nmpcbench.report.tables import render

    md = render(res.summary, "md")
    assert ("budget 40 runs per controller (raced: a candidate stops once its failed seeds "
            "exceed the best score") in md
    assert f"PID ({x.candidates} candidates, {x.pruned_runs} runs pruned): kp = " in md
    # reused on resume: the same file, nothing tuned again
    again = nb.run_study(study, out, workers=1, progress=False)
    assert again.execution.executed == 0
    assert not math.isnan(again.summary.comparisons[0].cells[0].tuned_value)
