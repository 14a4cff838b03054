"""The regression check fails on what matters: a real small study is measured once per session
(`nmpcbench baseline`), then its records are mutated the ways results go wrong."""

import json
import math
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from nmpcbench.cli import main
from nmpcbench.core.errors import ConfigError
from nmpcbench.study import baseline
from nmpcbench.study.baseline import Row
from nmpcbench.study.baseline_record import FLOOR, check_path
from nmpcbench.study.load import load_study
from nmpcbench.study.runner import run_study
from nmpcbench.study.summary import summarize_dir

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "studies" / "quick.toml"
SHIPPED = ROOT / "studies" / "baselines" / "quick.toml"

STUDY = """
[study]
name = "small"
runs = 8
seed = 0
reference = ["PID", "CACC (robust)"]
imports = ["study_helpers"]

[[variant]]
label = "CSTR 1.5 min"
plant = "cstr"
duration = 1.5
controllers = ["PID", "MPPI", "CACC (robust)"]

[[variant]]
label = "cart 40 s"
plant = "cart_spring"
duration = 40.0
controllers = ["push"]

[[controller]]
label = "PID"
name = "pid"

[[controller]]
label = "MPPI"
name = "mppi"
params = { samples = 50 }

[[controller]]
label = "CACC (robust)"
name = "cacc"
params = { variant = "robust" }

[[controller]]
label = "push"
name = "dither"
params = { amplitude = 0.0, kp = -3.0 }
"""
CSTR = "CSTR 1.5 min"


@pytest.fixture(scope="session")
def measured(tmp_path_factory):
    """The small study measured by the `baseline` command: (study file, baseline, folder of the
    recorded run)."""
    tmp = tmp_path_factory.mktemp("baseline")
    study = tmp / "small.toml"
    study.write_text(textwrap.dedent(STUDY))
    out = tmp / "small-baseline.toml"
    assert main(["baseline", str(study), "--out", str(out), "--path", "interpreted",
                 "--path", "ulp=+1", "--path", "ulp=-1", "--seeds", "100", "200",
                 "--workers", "2", "--keep", str(tmp / "m")]) == 0
    return study, out, tmp / "m" / "recorded"


def mutated(measured, tmp_path, cell: str, change) -> Path:
    """A copy of the recorded folder with ``change(record) -> record | None`` (None deletes)
    applied to the first half of the seeds of ``cell`` (``variant/controller`` folder)."""
    out = tmp_path / "mutated"
    shutil.copytree(measured[2], out)
    files = sorted((out / "runs" / cell).glob("seed_*.json"))
    assert len(files) == 8
    for f in files[:4]:
        rec = change(json.loads(f.read_text()))
        if rec is None:
            f.unlink()
        else:
            f.write_text(json.dumps(rec))
    return out


def failures(folder: Path, measured) -> list[baseline.Failure]:
    fails, n, _ = baseline.check(summarize_dir(folder)[2], baseline.load(measured[1]))
    assert n > 0
    return fails


def diverged(rec):
    metrics = {k: (v if k.startswith("time_") or k in ("n_clipped", "status", "convention")
                   else math.nan) for k, v in rec["metrics"].items()}
    return {**rec, "status": "diverged", "outcome": "diverged", "metrics": metrics}


def errored(rec):
    return {**rec, "status": "error", "outcome": "error", "metrics": {},
            "message": "RuntimeError: test"}


def test_recorded_and_identical_rerun_pass(measured, tmp_path, capsys):
    study_file, base, recorded = measured
    assert main(["check", str(recorded), "--baseline", str(base)]) == 0
    assert "checks passed" in capsys.readouterr().out
    run_study(load_study(study_file), tmp_path / "again", workers=1, progress=False)
    assert failures(tmp_path / "again", measured) == []


def test_half_of_a_cell_diverged_fails(measured, tmp_path, capsys):
    out = mutated(measured, tmp_path, "cstr-1.5-min/pid", diverged)
    cell = summarize_dir(out)[2].comparison(CSTR).cell("PID")
    assert cell.recorded == 8 and cell.finite == 4 and cell.criteria["ISE"].n == 4
    fails = failures(out, measured)
    assert {f.controller for f in fails} == {"PID"}
    assert {"outcome diverged", "outcome success", "finite"} <= {f.what for f in fails}
    assert main(["check", str(out), "--baseline", str(measured[1])]) == 1
    assert "FAIL CSTR 1.5 min / PID / outcome diverged: 4 outside [0, 0]" in \
        capsys.readouterr().out


def test_half_of_a_cell_errored_fails(measured, tmp_path):
    fails = failures(mutated(measured, tmp_path, "cstr-1.5-min/mppi", errored), measured)
    assert {f.controller for f in fails} == {"MPPI"}
    assert {"outcome error", "outcome success", "finite"} <= {f.what for f in fails}


def test_half_of_a_chaotic_cell_deleted_fails(measured, tmp_path):
    fails = failures(mutated(measured, tmp_path, "cstr-1.5-min/cacc-robust", lambda r: None),
                     measured)
    assert [f.what for f in fails if f.what == "recorded"] == ["recorded"]
    assert {f.controller for f in fails} == {"CACC (robust)"}


def test_one_outcome_changed_in_a_tight_cell_fails(measured, tmp_path):
    seen = []

    def off_target(rec):
        if seen:
            return rec
        seen.append(1)
        return {**rec, "outcome": "off_target"}

    fails = failures(mutated(measured, tmp_path, "cstr-1.5-min/pid", off_target), measured)
    assert {f.what for f in fails} == {"outcome success", "outcome off_target"}


def test_a_five_percent_change_of_mean_ise_fails(measured, tmp_path):
    study_file, _, recorded = measured
    text = study_file.read_text().replace('label = "PID"\nname = "pid"\n',
                                          'label = "PID"\nname = "pid"\n'
                                          'params = { gain_scale = 0.45 }\n')
    changed = tmp_path / "small.toml"
    changed.write_text(text)
    run_study(load_study(changed), tmp_path / "out", workers=1, progress=False)
    new = summarize_dir(tmp_path / "out")[2].comparison(CSTR).cell("PID").criteria["ISE"]
    old = summarize_dir(recorded)[2].comparison(CSTR).cell("PID").criteria["ISE"]
    assert 0.03 < new.mean / old.mean - 1 < 0.08  # the change this test is about
    fails = failures(tmp_path / "out", measured)
    assert "mean ISE" in {f.what for f in fails}
    assert {f.controller for f in fails} == {"PID"}  # every other cell still matches


def test_nan_against_a_number_fails_both_ways(measured, tmp_path):
    data = baseline.load(measured[1])
    nan_rows = [r for r in data.rows if r.kind == "mean" and math.isnan(r.value)]
    assert {r.controller for r in nan_rows} == {"push"}  # every run diverges
    recorded = json.loads(next((measured[2] / "runs" / "cart-40-s" / "push").glob(
        "*.json")).read_text())
    assert recorded["outcome"] == "diverged" and math.isnan(recorded["metrics"]["ISE"])

    def finite(rec):  # the runs now end well: a number where the baseline has NaN
        m = {k: 1.0 if k in ("ISE", "IAE", "ITSE", "ITAE", "effort", "smoothness")
             or k.startswith("rmse_") else v for k, v in rec["metrics"].items()}
        return {**rec, "status": "ok", "outcome": "off_target", "metrics": m}

    fails = failures(mutated(measured, tmp_path, "cart-40-s/push", finite), measured)
    assert any(f.what == "mean ISE" and "NaN in the baseline" in f.message for f in fails)
    row = Row("c", "x", "mean", "ISE", 2.0, 1.0, 3.0)
    assert row.accepts(2.0) and not row.accepts(3.5) and not row.accepts(math.nan)
    nan = Row("c", "x", "mean", "ISE", math.nan, math.nan, math.nan)
    assert nan.accepts(math.nan) and not nan.accepts(2.0)


def test_bands_follow_the_measurements(measured):
    rows = baseline.load(measured[1]).rows
    by = {(r.controller, r.kind, r.quantity): r for r in rows}
    # a smooth cell: counts exact, statistics within the relative floor
    pid = [r for r in rows if r.controller == "PID"]
    assert {r.kind for r in pid} >= {"recorded", "outcome", "finite", "mean"}
    for r in pid:
        if r.kind in ("mean", "median"):
            assert r.hi / r.value - 1 == pytest.approx(math.expm1(FLOOR), rel=1e-6)
        else:
            assert r.lo == r.value == r.hi
    assert by[("PID", "recorded", "")].value == 8
    assert by[("PID", "outcome", "diverged")].hi == 0  # never seen, and it may not appear
    # the chaotic cell (CACC's colony amplifies rounding): wider, measured bands
    cacc = by[("CACC (robust)", "mean", "ISE")]
    assert cacc.hi / cacc.value - 1 > 10 * FLOOR and "path rms" in cacc.basis
    assert by[("CACC (robust)", "outcome", "success")].lo < 8  # binomial, not exact


def test_check_refuses_other_seeds_and_reports_missing_cells(measured, tmp_path):
    study_file = measured[0]
    run_study(load_study(study_file, runs=8, seed=1), tmp_path / "s1", workers=1,
              progress=False)
    fails, n, _ = baseline.check(summarize_dir(tmp_path / "s1")[2], baseline.load(measured[1]))
    assert n == 0 and "seed" in str(fails[0])
    text = study_file.read_text().replace('controllers = ["PID", "MPPI", "CACC (robust)"]',
                                          'controllers = ["PID", "MPPI"]')
    fewer = tmp_path / "small.toml"
    fewer.write_text(text)
    run_study(load_study(fewer), tmp_path / "fewer", workers=1, progress=False)
    fails = failures(tmp_path / "fewer", measured)
    assert [(f.controller, f.what) for f in fails] == [("CACC (robust)", "cell")]


def test_baseline_arguments_fail_early(tmp_path, capsys):
    with pytest.raises(ConfigError, match="ulp=K"):
        check_path("fast")
    assert main(["baseline", str(QUICK), "--out", str(tmp_path / "b.toml"), "--seeds",
                 "5"]) == 2
    assert "at least two distinct base seeds" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("study = 'x'\nruns = 1\nseed = 0\nconvention = 'sum'\n"
                   "[[check]]\ncomparison = 'a'\n")
    with pytest.raises(ConfigError, match=r"check\[0\] is malformed"):
        baseline.load(bad)


def test_shipped_baseline_covers_the_quick_study():
    study = load_study(QUICK, build=False)  # its cells, read (test_config dry-runs it)
    data = baseline.load(SHIPPED)
    assert (data.study, data.runs, data.seed, data.convention) == (
        study.name, study.runs, study.seed, study.convention)
    cells = {(v.label, c) for v in study.variants for c in v.controllers}
    assert set(data.cells()) == cells
    for cell in cells:
        kinds = {r.kind for r in data.rows if (r.comparison, r.controller) == cell}
        assert kinds >= {"recorded", "outcome", "finite", "mean"}, cell
    assert all(r.basis for r in data.rows)
    assert all(r.lo <= r.value <= r.hi for r in data.rows if not math.isnan(r.value))
    header = SHIPPED.read_text().split("[[check]]")[0]
    assert "nmpcbench baseline studies/quick.toml" in header
    # the smooth cells carry the floor: a PID mean moves only with the code
    pid = [r for r in data.rows if r.controller == "PID" and r.kind == "mean"
           and np.isfinite(r.value)]
    assert pid and all(r.hi / r.value - 1 < 2 * FLOOR for r in pid)
    # format 2: every run of the study, its path, the exact tolerance and the paired level
    assert data.format == 2 and data.path["eval_path"] == "auto"
    assert {(r.comparison, r.controller, r.seed) for r in data.runs_recorded} == {
        (*cell, study.seed + i) for cell in cells for i in range(study.runs)}
    assert all("ISE" in r.values for r in data.runs_recorded)
    assert 0 < data.exact_tolerance <= 1e-6 and 0 < data.alpha < 0.01
    assert set(data.detects) == cells
    assert "Exact tier" in header and "Statistical tier" in header


@pytest.mark.slow
def test_quick_study_rerun_passes_and_a_changed_controller_fails(tmp_path, capsys):
    out = tmp_path / "quick"
    assert main(["run", str(QUICK), "--out", str(out), "--no-plots", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["check", str(out), "--baseline", str(SHIPPED)]) == 0
    text = QUICK.read_text().replace('paper_values = "paper/table5.csv"',
                                     f'paper_values = "{ROOT}/studies/paper/table5.csv"')
    old = 'label = "PID"\nname = "pid"\nestimator = "ekf"\n'
    changed = tmp_path / "quick.toml"
    changed.write_text(text.replace(old, old + "params = { gain_scale = 0.99 }\n"))
    # in a copy of the folder the run resumes: only the changed controller's cells run again
    shutil.copytree(out, tmp_path / "changed")
    assert main(["run", str(changed), "--out", str(tmp_path / "changed"), "--no-plots",
                 "--quiet"]) == 0
    assert "40 runs in" in capsys.readouterr().err  # PID's 2 cells x 20 runs
    assert main(["check", str(tmp_path / "changed"), "--baseline", str(SHIPPED)]) == 1
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("FAIL")]
    assert lines and all(" / PID / " in ln for ln in lines)


# ----------------------------------------------------------------------------- the two tiers
def copy_recorded(measured, tmp_path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(measured[2], out)
    return out


def edit_record(path: Path, change) -> dict:
    rec = json.loads(path.read_text())
    new = change(rec)
    path.write_text(json.dumps(new))
    return new


def test_exact_tier_names_a_run_moved_by_one_part_in_a_million(measured, tmp_path, capsys):
    out = copy_recorded(measured, tmp_path)
    f = sorted((out / "runs" / "cstr-1.5-min" / "pid").glob("seed_*.json"))[3]
    old = json.loads(f.read_text())["metrics"]["ISE"]

    def nudge(rec):
        rec["metrics"]["ISE"] = old * (1 + 1e-6)
        return rec

    seed = edit_record(f, nudge)["seed"]
    # the bands do not see it (the mean moves by 1e-6 / 8): only the exact tier does
    assert failures(out, measured) == []
    assert main(["check", str(out), "--baseline", str(measured[1])]) == 1
    text = capsys.readouterr().out
    assert text.startswith("tier: exact")
    moved = [ln for ln in text.splitlines() if ln.startswith("MOVED")]
    assert moved == [f"MOVED CSTR 1.5 min / PID / seed {seed} / ISE: {old:.10g} -> "
                     f"{old * (1 + 1e-6):.10g} (+1e-06 relative)"]
    assert "1 of 32 runs moved" in text


def test_exact_tier_names_a_flipped_outcome(measured, tmp_path, capsys):
    out = copy_recorded(measured, tmp_path)
    f = sorted((out / "runs" / "cstr-1.5-min" / "cacc-robust").glob("seed_*.json"))[0]
    before = json.loads(f.read_text())["outcome"]
    flipped = "off_target" if before != "off_target" else "success"
    seed = edit_record(f, lambda r: {**r, "outcome": flipped})["seed"]
    assert main(["check", str(out), "--baseline", str(measured[1])]) == 1
    text = capsys.readouterr().out
    assert f"MOVED CSTR 1.5 min / CACC (robust) / seed {seed} / outcome: {before} -> " \
           f"{flipped}" in text


def test_tier_follows_the_evaluation_path(measured, tmp_path, capsys):
    recorded = measured[2]
    assert main(["check", str(recorded), "--baseline", str(measured[1])]) == 0
    text = capsys.readouterr().out
    assert text.startswith("tier: exact") and "all 32 runs reproduced" in text
    out = copy_recorded(measured, tmp_path)
    for f in out.glob("runs/*/*/seed_*.json"):  # as if another compiler flag had made them
        edit_record(f, lambda r: {**r, "provenance": {**r["provenance"], "cflags": "-O3"}})
    assert main(["check", str(out), "--baseline", str(measured[1])]) == 0
    text = capsys.readouterr().out
    assert text.startswith("tier: statistical (the evaluation path differs: cflags '-O3' here")
    # 8 runs cannot reach the level of 36 tests (2/2^8 > 0.01/36): the cell says so
    assert "cell CSTR 1.5 min / PID: paired signed-rank detects no shift up to x5" in text
    assert "8 pairs cannot reach alpha" in text
    # a format-1 baseline (no runs): bands only, said so
    old = tmp_path / "old.toml"
    old.write_text(measured[1].read_text().split("[[run]]")[0].replace("format = 2\n", ""))
    assert main(["check", str(recorded), "--baseline", str(old)]) == 0
    assert capsys.readouterr().out.startswith("tier: bands (the baseline records no runs")


def test_paired_tests_catch_a_five_percent_shift_of_a_heavy_tailed_cell():
    from nmpcbench.study.baseline_runs import RunValue, detectable_shift, paired

    rng = np.random.default_rng(10000)  # held-out seeds, never a study's
    ise = np.exp(rng.normal(0.0, 1.5, 20)) * np.where(rng.random(20) < 0.15, 200.0, 1.0)
    base = [RunValue("c", "k", s, "success", {"ISE": float(v)}) for s, v in enumerate(ise)]
    alpha = 0.01 / 24  # as for the quick study's 24 cells of one paired test
    noise = rng.normal(0.0, 0.02, 200)  # per-run log moves of another path

    def shifted(d, e):
        return {rv.key: RunValue("c", "k", rv.seed, "success",
                                 {"ISE": rv.values["ISE"] * (1 + d) * float(np.exp(x))})
                for rv, x in zip(base, e, strict=True)}

    hits = sum(bool(paired(shifted(0.05, rng.choice(noise, 20)), base, alpha)[0])
               for _ in range(50))
    nulls = sum(bool(paired(shifted(0.0, rng.choice(noise, 20)), base, alpha)[0])
                for _ in range(50))
    assert hits >= 48 and nulls <= 1
    # an unpaired comparison of the same cell sees nothing: the run-to-run spread hides it
    new = np.asarray([v.values["ISE"] for v in shifted(0.05, rng.choice(noise, 20)).values()])
    from scipy import stats
    assert stats.mannwhitneyu(ise, new).pvalue > 0.5
    d = detectable_shift(ise, noise, alpha, rng=rng, reps=200)
    assert 0.005 < d <= 0.05
    assert detectable_shift(ise, np.zeros(0), alpha, rng=rng, reps=50) < 1e-5  # no noise


@pytest.mark.slow
def test_mutation_harness_catches_real_source_mutations(capsys, monkeypatch):
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location("mutation_harness",
                                                  ROOT / "benchmarks" / "mutation_harness.py")
    harness = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "mutation_harness", harness)  # its dataclasses need it
    spec.loader.exec_module(harness)
    assert len(harness.MUTATIONS) >= 12
    assert {m.area for m in harness.MUTATIONS} >= {"controller", "estimator", "plant",
                                                   "metrics", "simulator"}
    few = ["cacc_sigma_v_cstr_halved", "pid_derivative_sign", "cstr_k0_plus_1pct",
           "itae_weighted_by_t_plus_dt"]
    assert harness.main(["--runs", "2", "--workers", "2", "--only", *few]) == 0
    out = capsys.readouterr().out
    assert "4 of 4 mutations failed the exact check" in out
    assert "the unmutated copy reproduced every run" in out
