"""The tuning phase of a study: spaces, samplers, the objective, determinism across
executors, tuned.toml and its reuse on resume, and where the tuned parameters appear."""

import json
import math

import numpy as np
import pytest
from tuning_helpers import tiny_study

import nmpcbench as nb
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import controller_class, create_controller, create_plant
from nmpcbench.plugins.space import Dimension, declared_space
from nmpcbench.study import tuning as tuning_mod
from nmpcbench.study.samplers import SAMPLERS, search
from nmpcbench.study.tuning import TUNED_FILE, tune_study


def _tiny(tmp_path, sampler="tpe"):
    return nb.load_study(tiny_study(tmp_path / f"tiny_{sampler}.toml", 1.2, sampler=sampler))


def test_dimensions_map_the_unit_interval_onto_their_values():
    log = Dimension("kp", "float", 0.1, 10.0, log=True)
    assert log.decode(0.0) == pytest.approx(0.1) and log.decode(0.5) == pytest.approx(1.0)
    assert log.decode(1.0) == pytest.approx(10.0)
    lin = Dimension("x", "float", -1.0, 1.0)
    assert lin.decode(0.75) == pytest.approx(0.5)
    ints = Dimension("horizon", "int", 3, 5)
    assert [ints.decode(z) for z in (0.0, 0.34, 0.67, 1.0)] == [3, 4, 5, 5]
    ch = Dimension("solver", "choice", choices=("sqp", "rti"))
    assert [ch.decode(z) for z in (0.0, 0.49, 0.5, 1.0)] == ["sqp", "sqp", "rti", "rti"]


@pytest.mark.parametrize("name", ["pid", "nmpc", "mppi", "pfmpc", "lqr", "cacc"])
def test_every_shipped_controller_declares_a_valid_space(name):
    cls = controller_class(name)
    dims = declared_space(cls, name)
    assert dims and all(d.kind in ("float", "int") for d in dims)
    fields = set(cls.Config.__dataclass_fields__)
    assert {d.name for d in dims} <= fields
    # a candidate of the space is a valid configuration of the controller
    create_controller(name, {d.name: d.decode(0.5) for d in dims})


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_samplers_spend_exactly_the_budget_and_return_the_best_seen(sampler):
    dims = [Dimension("a", "float", 0.01, 100.0, log=True), Dimension("b", "int", 0, 9)]
    batches = []

    def objective(batch):
        batches.append(len(batch))
        return [(math.log10(p["a"]) - 0.5) ** 2 + (p["b"] - 4) ** 2 for p in batch]

    found = search(dims, objective, 23, sampler=sampler, seed=3, batch=5)
    assert sum(batches) == found.evaluated == 23 == len(found.history)
    assert found.value == min(v for _, v in found.history)
    assert found.params == next(p for p, v in found.history if v == found.value)
    again = search(dims, objective, 23, sampler=sampler, seed=3, batch=5)
    assert again.history == found.history  # seeded: the same candidates in the same order


def test_tpe_and_de_beat_their_first_candidates_on_a_smooth_bowl():
    dims = [Dimension(k, "float", 1e-3, 1e3, log=True) for k in "abc"]

    def objective(batch):
        return [sum(math.log10(p[k]) ** 2 for k in "abc") for p in batch]

    for sampler in ("tpe", "de"):
        found = search(dims, objective, 120, sampler=sampler, seed=0, batch=8)
        first = min(v for _, v in found.history[:8])
        assert found.value < 0.5 * first, sampler


def test_the_tuned_value_is_the_mean_criterion_of_the_tuned_parameters(tmp_path):
    study = _tiny(tmp_path)
    tuned = tune_study(study, None, workers=1, progress=False)
    (x,) = tuned.tuned
    assert x.candidates == 4 and set(x.params) == {"kp", "kd"}
    plant = create_plant("cart_spring", "6s", duration=1.2)
    again = np.mean([evaluate(simulate(plant, create_controller(
        "pid", {"ki": 0.5, "estimator": "true", **x.params}), s))["ISE"]
        for s in (10000, 10001)])
    assert x.value == pytest.approx(again, rel=1e-12)
    # the evaluation runs use them over the controller's own parameters
    assert tuned.variants[0].controller_params["PID"] == x.params
    assert study.variants[0].controller_params == {}


def test_a_diverged_run_scores_the_penalty(tmp_path, monkeypatch):
    study = _tiny(tmp_path, "sobol")
    real = tuning_mod.score_run
    monkeypatch.setattr(tuning_mod, "score_run", lambda spec: (
        {"status": "diverged", "metrics": {"ISE": 1.0}} if spec.seed == 10001 else real(spec)))
    x = tune_study(study, None, workers=1, progress=False).tuned[0]
    assert x.value > 1e9 / 2  # every candidate had a diverged seed: (ISE + 1e9) / 2


def test_serial_and_two_processes_tune_the_same_parameters(tmp_path):
    study = _tiny(tmp_path)
    serial = tune_study(study, None, workers=1, progress=False).tuned
    parallel = tune_study(study, None, workers=2, progress=False).tuned
    assert serial == parallel


def test_dask_tunes_the_same_parameters_as_serial(tmp_path):
    distributed = pytest.importorskip("distributed")
    study = _tiny(tmp_path, "de")
    serial = tune_study(study, None, workers=1, progress=False).tuned
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        dask = tune_study(study, None, scheduler=cluster.scheduler_address,
                          progress=False).tuned
    assert serial == dask


def test_tuned_toml_is_reused_on_resume_and_reaches_tables_summary_frames(tmp_path,
                                                                         monkeypatch):
    study = _tiny(tmp_path, "de")
    out = tmp_path / "out"
    res = nb.run_study(study, out, workers=1, progress=False)
    text = (out / TUNED_FILE).read_text()
    import tomllib

    data = tomllib.loads(text)
    assert data["budget"] == 8 and data["seeds"] == [10000, 10001]
    assert data["metric"] == "ISE" and data["sampler"] == "de"
    (cell,) = data["cell"]
    assert (cell["variant"], cell["controller"], cell["candidates"], cell["runs"]) == (
        "cart", "PID", 4, 8)
    # the evaluation runs ran the tuned parameters
    assert all(r["params"]["kp"] == cell["params"]["kp"] for r in res.records)
    assert res.cells.loc[0, "tuned_kp"] == cell["params"]["kp"]
    assert res.cells.loc[0, "tuned_value"] == cell["value"]
    c = res.summary.comparisons[0].cells[0]
    assert c.tuned == cell["params"] and res.summary.tuning.budget == 8
    from nmpcbench.study.summary import Summary

    assert Summary.from_json(json.loads(json.dumps(res.summary.to_json()))) == res.summary
    from nmpcbench.report.tables import render

    md = render(res.summary, "md")
    assert (f"Tuned on seeds 10000-10001, budget 8 runs per controller (4 candidates, mean "
            f"ISE, sampler de): PID: kp = {cell['params']['kp']:.4g}") in md

    def never(*a, **k):
        raise AssertionError("a reused cell must not be tuned again")

    monkeypatch.setattr(tuning_mod, "tune_cell", never)
    again = nb.run_study(study, out, workers=1, progress=False)
    assert again.execution.executed == 0 and again.execution.resumed == 2
    assert (out / TUNED_FILE).read_text() == text
    # a changed tuning setting tunes again
    other = _tiny(tmp_path, "sobol")
    with pytest.raises(AssertionError, match="must not be tuned again"):
        nb.run_study(other, out, workers=1, progress=False)


def test_the_untuned_point_is_a_candidate_so_tuning_never_scores_worse():
    """``start`` is evaluated first, counts against the budget, and wins where nothing the
    sampler tries beats it; TPE learns from it."""
    from nmpcbench.study.samplers import search

    dims = [Dimension("a", "float", 1e-3, 1e3, log=True)]
    seen: list[float] = []

    def objective(batch):
        seen.extend(p["a"] for p in batch)
        return [0.0 if p["a"] == 0.123 else 1.0 + abs(p["a"]) for p in batch]

    for sampler in ("tpe", "de", "sobol"):
        seen.clear()
        found = search(dims, objective, 6, sampler=sampler, seed=10_000, start={"a": 0.123})
        assert seen[0] == 0.123 and len(seen) == 6
        assert found.params == {"a": 0.123} and found.value == 0.0


def test_untuned_point_reads_the_built_controllers_defaults():
    import nmpcbench as nb
    from nmpcbench.study.tuning import untuned_point

    study = nb.Study.build({"name": "t", "runs": 1, "tuning": {"budget": 6}},
                           [{"label": "C", "plant": "cstr", "duration": 0.5}],
                           [{"label": "MPPI", "name": "mppi", "tune": "default"},
                            {"label": "NMPC", "name": "nmpc", "tune": "default"}], build=False)
    v = study.variants[0]
    dims = [Dimension.from_json(d) for d in study.controller("MPPI").tune]
    assert untuned_point(study, v, "MPPI", dims) == {"temperature": 0.1, "sigma": 0.1}
    dims = [Dimension.from_json(d) for d in study.controller("NMPC").tune]
    # its horizon is automatic (None): the start point has the horizon it resolves to,
    # Table 2's T_p = 10 steps on the CSTR
    assert untuned_point(study, v, "NMPC", dims) == {"q": 1.0, "r": 1.0, "horizon": 10}


def test_an_nmpc_cell_is_tuned_from_its_resolved_default_horizon(monkeypatch):
    """The first candidate the tuning scores is the NMPC as it runs untuned; a resolved
    horizon outside the searched range gives no start point (it is not a candidate)."""
    import nmpcbench as nb
    from nmpcbench.study.tuning import cell_dims, tune_cell, untuned_point

    def study_with(tune):
        return nb.Study.build({"name": "t", "runs": 1, "tuning": {"budget": 6}},
                              [{"label": "C", "plant": "cstr", "duration": 0.5}],
                              [{"label": "NMPC", "name": "nmpc", "tune": tune}], build=False)

    study = study_with({"q": [0.1, 100.0], "horizon": [3, 25]})
    v = study.variants[0]
    asked = []

    def evaluate(specs):
        asked.extend(s.controller_params() for s in specs)
        return [{"status": "ok", "metrics": {"ISE": 1.0}} for _ in specs]

    start = untuned_point(study, v, "NMPC", cell_dims(study, "NMPC"))
    assert start == {"q": 1.0, "horizon": 10}
    tune_cell(study, v, "NMPC", evaluate, start=start)
    assert (asked[0]["q"], asked[0]["horizon"]) == (1.0, 10)
    outside = study_with({"horizon": [12, 25]})
    assert untuned_point(outside, v, "NMPC", cell_dims(outside, "NMPC")) is None


def test_a_tuned_toml_of_another_start_point_or_tuner_is_tuned_again(tmp_path, monkeypatch,
                                                                     capsys):
    """tuned.toml records what each cell's tuning depended on (tuner version, start point,
    space, settings); a cell whose record differs is tuned again and the line says why."""
    import tomllib

    study = _tiny(tmp_path, "sobol")
    out = tmp_path / "out"
    tune_study(study, out, workers=1, progress=False)
    path = out / TUNED_FILE
    data = tomllib.loads(path.read_text())
    (cell,) = data["cell"]
    assert data["tuner"] == tuning_mod.TUNER_VERSION and data["budget"] == 8
    start = tuning_mod.untuned_point(study, study.variants[0], "PID",
                                     tuning_mod.cell_dims(study, "PID"))
    assert start is not None and cell["start"] == pytest.approx(start)  # the PID's auto gains
    assert [d["name"] for d in cell["space"]] == ["kp", "kd"]
    assert cell["space"][0]["low"] == 0.05 and cell["space"][0]["high"] == 5.0
    calls = []
    real = tuning_mod.tune_cell

    def counting(*a, **k):
        calls.append(k.get("start"))
        return real(*a, **k)

    monkeypatch.setattr(tuning_mod, "tune_cell", counting)
    tune_study(study, out, workers=1, progress=True)
    assert calls == []  # unchanged: reused
    # another start point (as after a change of what untuned_point resolves) tunes again
    monkeypatch.setattr(tuning_mod, "untuned_point", lambda *a: {"kp": 0.5, "kd": 0.5})
    again = tune_study(study, out, workers=1, progress=True)
    assert calls == [{"kp": 0.5, "kd": 0.5}]
    assert "tuned with a different start point" in capsys.readouterr().err
    assert tomllib.loads(path.read_text())["cell"][0]["start"] == {"kp": 0.5, "kd": 0.5}
    assert again.tuned[0].candidates == 4
    # a file written before the tuner recorded its basis (no tuner, start, space; the hash
    # of the run, space and settings alone) is tuned again as a whole
    import dataclasses
    import hashlib

    from nmpcbench.study import runner

    before = {"run": runner.cell_run(study, study.variants[0], "PID", 0, 0).hash,
              "space": list(study.controller("PID").tune),
              "tuning": dataclasses.asdict(study.tuning)}
    h = hashlib.sha256(json.dumps(before, sort_keys=True).encode()).hexdigest()[:16]
    lines = [f'hash = "{h}"' if line.startswith("hash") else line
             for line in path.read_text().splitlines()
             if not line.startswith(("tuner", "start", "space"))]
    path.write_text("\n".join(lines))
    tune_study(study, out, workers=1, progress=True)
    assert len(calls) == 2
    assert "tuned with a different tuner (version before 2, now 2)" in capsys.readouterr().err


def test_a_cell_tuned_by_other_code_is_refused_rerun_or_accepted_as_other_code_says(
        tmp_path, monkeypatch, capsys):
    """tuned.toml records the evaluation path (source hash, compiler, ...) that tuned each
    cell; reusing a cell tuned by other code follows ``other_code`` as a run's record does."""
    import tomllib

    from nmpcbench.core.errors import ConfigError
    from nmpcbench.study.provenance import EVALUATION_PATH, provenance

    study = _tiny(tmp_path, "sobol")
    out = tmp_path / "out"
    tune_study(study, out, workers=1, progress=False)
    path = out / TUNED_FILE
    (cell,) = tomllib.loads(path.read_text())["cell"]
    here = provenance(study.imports)
    assert cell["path"] == {k: here[k] for k in EVALUATION_PATH}
    # as if tuned by an older checkout: only the source hash differs
    path.write_text(path.read_text().replace(here["source_hash"], "0123456789abcdef"))
    calls = []
    real = tuning_mod.tune_cell
    monkeypatch.setattr(tuning_mod, "tune_cell",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    with pytest.raises(ConfigError, match="'PID' on 'cart' was tuned by other code .*"
                       "source_hash '0123456789abcdef' -> .*--other-code rerun"):
        nb.run_study(study, out, workers=1, progress=False)
    assert calls == [] and not (out / "runs").exists()  # refused before anything ran
    accepted = tune_study(study, out, workers=1, progress=False, other_code="accept")
    assert calls == [] and accepted.tuned[0].params == cell["params"]
    assert "0123456789abcdef" in path.read_text()  # kept as it was recorded
    again = tune_study(study, out, workers=1, progress=True, other_code="rerun")
    assert calls == [1] and "tuned by other code: source_hash" in capsys.readouterr().err
    assert tomllib.loads(path.read_text())["cell"][0]["path"]["source_hash"] == here[
        "source_hash"]
    assert again.tuned[0].params == cell["params"]  # the same code tunes the same
    # a file without the path (written before it was recorded) is not compared: reused
    text = path.read_text()
    path.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("path =")))
    tune_study(study, out, workers=1, progress=False)
    assert calls == [1]
