"""Results as pandas DataFrames: runs, cells and trajectories of a results folder."""

import json

import numpy as np
import pandas as pd
import pytest

import nmpcbench as nb
from nmpcbench.study.records import record_paths

STUDY = """
[study]
runs = 3
seed = 4
imports = ["study_helpers"]
[[variant]]
label = "CSTR"
plant = "cstr"
duration = 0.5
[[variant]]
label = "cart"
plant = "cart_spring"
duration = 40.0
[[controller]]
label = "PID"
name = "pid"
[[controller]]
label = "push"
name = "dither"
params = { amplitude = 0.0, kp = -3.0 }
"""


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("results")
    path = tmp / "s.toml"
    path.write_text(STUDY)
    return nb.run_study(path, tmp / "out", workers=1, progress=False, plots=False)


def test_run_study_returns_what_load_results_reads(results):
    assert results.execution.executed == 12
    again = nb.load_results(results.path)
    pd.testing.assert_frame_equal(results.runs, again.runs)
    pd.testing.assert_frame_equal(results.cells, again.cells)


def test_python_and_the_command_line_write_the_same_artifacts(results, tmp_path, capsys):
    """One pipeline: nb.run_study leaves what `nmpcbench run` leaves, table for table."""
    from nmpcbench.cli import main

    out = tmp_path / "cli"
    assert main(["run", str(results.path.parent / "s.toml"), "--out", str(out), "--workers", "1",
                 "--quiet", "--no-plots", "--wide"]) == 0
    printed = capsys.readouterr().out
    for name in ("summary.json", "table.md", "table.tex", "table.csv", "study.toml",
                 "index.html"):
        assert (results.path / name).is_file() and (out / name).is_file(), name
    assert (results.path / "study.toml").read_text() == (out / "study.toml").read_text()
    assert (out / "table.md").read_text().strip() in printed
    cli_runs = nb.load_results(out).runs  # the same numbers (step times aside)
    cols = ["variant", "controller", "seed", "outcome", "ISE", "IAE", "ITSE", "ITAE", "effort"]
    pd.testing.assert_frame_equal(results.runs[cols], cli_runs[cols])
    md = [(results.path / "table.md").read_text().splitlines(),
          (out / "table.md").read_text().splitlines()]
    assert len(md[0]) == len(md[1]) and md[0][:3] == md[1][:3]


def test_runs_frame_has_one_row_per_run_with_every_metric(results):
    runs = results.runs
    assert len(runs) == 12
    assert list(runs.columns[:11]) == ["variant", "controller", "controller_name", "seed",
                                       "index", "status", "outcome", "ISE", "IAE", "ITSE",
                                       "ITAE"]
    assert {"rmse_C", "rmse_T", "effort", "smoothness", "time_median_ms", "time_p95_ms",
            "wall_time_s", "source_hash"} <= set(runs.columns)
    assert list(runs["seed"][:3]) == [4, 5, 6] and list(runs["variant"][:6]) == ["CSTR"] * 6
    pushed = runs[(runs.variant == "cart") & (runs.controller == "push")]
    assert set(pushed.status) == {"diverged"} and pushed["ISE"].isna().all()
    rec = next(r for r in results.records if r["controller"] == "PID" and r["seed"] == 5
               and r["variant"] == "CSTR")
    row = runs[(runs.controller == "PID") & (runs.seed == 5) & (runs.variant == "CSTR")]
    assert row["ISE"].item() == rec["metrics"]["ISE"]


def test_cells_frame_is_the_summary(results):
    cells = results.cells.set_index(["variant", "controller"])
    runs = results.runs
    pid = runs[(runs.variant == "CSTR") & (runs.controller == "PID")]
    assert cells.loc[("CSTR", "PID"), "ISE_mean"] == pytest.approx(pid["ISE"].mean(), rel=1e-12)
    assert cells.loc[("CSTR", "PID"), "ISE_std"] == pytest.approx(pid["ISE"].std(), rel=1e-12)
    assert cells.loc[("cart", "push"), "finite"] == 0
    assert cells.loc[("cart", "push"), "outcome_success"] == 0
    assert cells.loc[("cart", "push"), "outcome_diverged"] == 3


def test_trajectories_are_named_with_units_and_indexed_by_time(results):
    df = results.trajectories("CSTR", "PID", 5)
    assert df.index.name == "t [min]" and df.index[1] == pytest.approx(0.05)
    assert list(df.columns) == ["C [mol/l]", "T [K]", "C_hat [mol/l]", "T_hat [K]",
                                "T_meas [K]", "qc [l/min]", "C_ref [mol/l]"]
    rec = next(r for r in results.records if r["key"].endswith("seed_000005")
               and r["variant"] == "CSTR" and r["controller"] == "PID")
    with np.load(record_paths(results.path, rec["key"])[1]) as z:
        np.testing.assert_array_equal(df["C [mol/l]"].to_numpy(), z["x"][:, 0])
        np.testing.assert_array_equal(df["qc [l/min]"].to_numpy()[:-1], z["u"][:, 0])
    assert np.isnan(df["qc [l/min]"].iloc[-1])  # no input is applied at the final instant
    with pytest.raises(nb.ConfigError, match="no run of variant 'CSTR', controller 'PID', "
                       "seed 99"):
        results.trajectories("CSTR", "PID", 99)


def test_loading_an_empty_folder_says_what_to_do(tmp_path):
    with pytest.raises(nb.ConfigError, match="no study.json here"):
        nb.load_results(tmp_path)


def test_the_automatic_settings_as_resolved_reach_the_cells_and_the_caption(results):
    """What a controller resolved from its automatic settings (``K_used`` where ``K`` is
    "auto" or None) is a cell field, a DataFrame column and a caption line."""
    from nmpcbench.report.tables import render
    from nmpcbench.study.summary import Summary

    recs = [r for r in results.records if (r["variant"], r["controller"]) == ("CSTR", "PID")]
    config = recs[0]["meta"]["controller_config"]
    auto = {k[:-5]: v for k, v in config.items() if k.endswith("_used")
            and config.get(k[:-5], "auto") in ("auto", None) and k != "eval_path_used"}
    assert auto  # the PID resolves its gains and estimator
    cell = results.summary.comparison("CSTR").cells[0]
    assert cell.controller == "PID" and cell.resolved == dict(sorted(auto.items()))
    cells = results.cells.set_index(["variant", "controller"])
    for k, v in auto.items():
        assert cells.loc[("CSTR", "PID"), f"resolved_{k}"] == v
    line = "PID: " + ", ".join(f"{k} {v}" for k, v in sorted(auto.items()))
    assert f"Automatic settings as resolved: {line}" in render(results.summary, "md")
    assert Summary.from_json(json.loads(json.dumps(results.summary.to_json()))) == (
        results.summary)


def test_resolved_settings_keep_automatic_scalar_choices_only():
    from nmpcbench.study.summary import resolved_settings

    def rec(**config):
        return {"meta": {"controller_config": config}}

    recs = [rec(feedback="auto", feedback_used="lqr", horizon=None, horizon_used=22,
                estimator="ekf", estimator_used="ekf", eval_path="auto",
                eval_path_used="compiled", law=None, law_used={"K": [1.0]}),
            rec(feedback="auto", feedback_used="lqr", horizon=None, horizon_used=30)]
    assert resolved_settings(recs) == {"feedback": "lqr", "horizon": "varies"}
    assert resolved_settings([{"meta": {}}, {}]) == {}  # records without the configuration
