"""Summary statistics, paired differences, the summary's JSON, and the Markdown / LaTeX / CSV
tables, on a real small study."""

import csv
import io
import json
import math
import textwrap
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from nmpcbench.report.tables import render
from nmpcbench.study.load import load_study
from nmpcbench.study.runner import load_records, run_study
from nmpcbench.study.statistics import MIN_PAIRS, describe, paired_difference
from nmpcbench.study.summary import Summary, read_summary, summarize, write_summary

STUDY = """
[study]
runs = 16
seed = 0
reference = ["PID", "PID, Table 4"]
paper_values = "table.csv"
convention = "integral"

[[variant]]
label = "CSTR 6.5 min"
plant = "cstr"
duration = 2.0
[variant.paper]
problem = "cstr"
horizon = 6.5
rows = { "PID, Table 4" = "PID" }

[[controller]]
label = "PID"
name = "pid"

[[controller]]
label = "PID, Table 4"
name = "pid"
params = { gains = "paper" }

[[controller]]
label = "PID x0.5"
name = "pid"
params = { gain_scale = 0.5 }
"""


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    (tmp / "table.csv").write_text("# a comment line\nproblem,horizon,controller,ISE,IAE,ITSE,"
                                   "ITAE\ncstr,6.5,PID,0.0435,0.8012,0.0941,1.4023\n"
                                   "cstr,6.5,Other (2007),0.0168,0.6951,0.0185,1.1510\n")
    (tmp / "s.toml").write_text(textwrap.dedent(STUDY))
    study = load_study(tmp / "s.toml")
    run_study(study, tmp / "out", workers=1, progress=False)
    recs = load_records(tmp / "out", study)
    return study, recs, summarize(study, recs), tmp / "out"


def ise(recs, controller):
    return {r["seed"]: r["metrics"]["ISE"] for r in recs if r["controller"] == controller}


def test_statistics_match_the_records(results):
    _study, recs, summary, _ = results
    comp = summary.comparisons[0]
    assert comp.report_unit == "mol/l" and comp.time_unit == "min" and comp.input_units == (
        "l/min",)
    assert comp.unmeasured == (0,) and comp.estimated == ("C",)
    cell = comp.cell("PID, Table 4")
    v = np.array(list(ise(recs, "PID, Table 4").values()))
    st = cell.criteria["ISE"]
    assert (cell.expected, cell.recorded, cell.finite, st.n) == (16, 16, 16, 16)
    assert st.mean == pytest.approx(v.mean(), rel=1e-12)
    assert st.std == pytest.approx(v.std(ddof=1), rel=1e-12)
    assert (st.q1, st.median, st.q3) == pytest.approx(tuple(np.quantile(v, [.25, .5, .75])))
    assert st.iqr > 0
    eff = np.array([r["metrics"]["effort"] for r in recs if r["controller"] == "PID"])
    assert comp.cell("PID").effort.mean == pytest.approx(eff.mean(), rel=1e-12)
    assert cell.paper == "PID" and comp.paper[0].ours == "PID, Table 4"
    assert comp.paper[1].name == "Other (2007)" and comp.paper[1].ours is None
    assert cell.success_rate == cell.outcomes.get("success", 0) / 16
    assert 0 < comp.cell("PID").time_median_ms <= comp.cell("PID").time_p95_ms
    # per-step info (the PID saturates in its first steps), summed over all steps of all runs
    assert sum(comp.cell("PID").info_counts["saturated"].values()) == 16 * 40


def test_one_block_of_paired_differences_per_reference(results):
    study, recs, summary, _ = results
    comp = summary.comparisons[0]
    assert [b.reference for b in comp.paired] == ["PID", "PID, Table 4"]
    assert [r.controller for r in comp.paired[0].rows] == ["PID, Table 4", "PID x0.5"]
    assert [r.controller for r in comp.paired[1].rows] == ["PID", "PID x0.5"]
    d = comp.paired[0].rows[1].differences["ISE"]
    a, b = ise(recs, "PID x0.5"), ise(recs, "PID")
    seeds = sorted(a)
    diff = np.array([a[s] - b[s] for s in seeds])
    assert d.n == 16 >= MIN_PAIRS and d.method == "BCa"
    assert d.mean == pytest.approx(diff.mean(), rel=1e-12)
    assert d.median == pytest.approx(np.median(diff), rel=1e-12)
    assert d.lo < d.mean < d.hi and d.significant == (d.lo > 0 or d.hi < 0)
    # the interval is scipy's paired BCa bootstrap (same resamples: the rng is reproducible)
    again = summarize(study, recs)
    assert again.to_json() == summary.to_json()  # seeded: deterministic


def test_summary_json_round_trip_is_exact(results, tmp_path):
    _, recs, summary, _ = results
    text = json.dumps(summary.to_json())
    back = Summary.from_json(json.loads(text))
    assert json.dumps(back.to_json()) == text
    assert back.comparisons[0].cell("PID").criteria["ISE"] == \
        summary.comparisons[0].cell("PID").criteria["ISE"]
    # NaN is written as null and read back as NaN
    one = summarize(results[0], [r for r in recs if r["controller"] != "PID x0.5"
                                 or r["seed"] == 0])
    path = write_summary(tmp_path, one)
    assert '"std": null' in path.read_text() and "NaN" not in path.read_text()
    st = read_summary(tmp_path).comparisons[0].cell("PID x0.5").criteria["ISE"]
    assert st.n == 1 and math.isnan(st.std) and math.isnan(st.q1) and np.isfinite(st.mean)


def test_failed_runs_never_enter_a_statistic(results):
    study, recs, _summary, _ = results
    # a run that left the box at its last sample: its record may hold finite numbers
    marked = [{**r, "status": "diverged", "outcome": "diverged"}
              if r["controller"] == "PID" and r["seed"] < 3 else r for r in recs]
    cell = summarize(study, marked).comparisons[0].cell("PID")
    kept = [v for s, v in ise(recs, "PID").items() if s >= 3]
    assert cell.recorded == 16 and cell.finite == 13 and cell.outcomes["diverged"] == 3
    assert cell.criteria["ISE"].n == 13
    assert cell.criteria["ISE"].mean == pytest.approx(np.mean(kept), rel=1e-12)
    assert cell.rmse["C"].n == 13 and cell.effort.n == 13
    block = summarize(study, marked).comparisons[0].paired[1]  # to "PID, Table 4"
    assert {r.controller: r for r in block.rows}["PID"].differences["ISE"].n == 13


def test_enters_statistics_admits_ended_runs_of_any_other_outcome():
    from nmpcbench.study.summary import enters_statistics, value

    ok = {"status": "ok", "outcome": "success", "metrics": {"ISE": 2.0}}
    assert enters_statistics(ok) and value(ok, "ISE") == 2.0
    quench = {**ok, "outcome": "quench"}  # a failure mode, but the run ended: its numbers count
    assert enters_statistics(quench) and value(quench, "ISE") == 2.0
    for bad in ({**ok, "outcome": "diverged"}, {**ok, "status": "diverged"},
                {**ok, "status": "error", "outcome": "error"}, {"metrics": {"ISE": 2.0}}):
        assert not enters_statistics(bad) and math.isnan(value(bad, "ISE"))


def test_describe_and_paired_difference_edge_cases(monkeypatch):
    assert describe([]).n == 0 and math.isnan(describe([np.nan]).mean)
    one = describe([2.0, np.nan])
    assert (one.n, one.mean, one.median) == (1, 2.0, 2.0) and math.isnan(one.std)
    rng = np.random.default_rng(0)
    a = rng.normal(1.0, 1.0, 20)
    same = paired_difference(a, a - 0.5, rng)
    assert (same.method, same.lo, same.hi, same.significant) == ("constant", 0.5, 0.5, True)
    zero = paired_difference(a, a, rng)
    assert zero.method == "constant" and not zero.significant
    few = paired_difference(a[:MIN_PAIRS - 1], a[:MIN_PAIRS - 1] * 0, rng)
    assert few.method == "too few pairs" and math.isnan(few.lo) and not few.significant
    assert few.mean == pytest.approx(a[:MIN_PAIRS - 1].mean())
    none = paired_difference([np.nan, 1.0], [1.0, np.nan], rng)
    assert none.method == "no pairs" and none.n == 0
    # scipy's own paired BCa interval, same generator state
    b = rng.normal(0.0, 1.0, 20)
    res = paired_difference(a, b, np.random.default_rng(5), resamples=3000)
    ref = stats.bootstrap((a, b), lambda x, y, axis: np.mean(x - y, axis=axis), paired=True,
                          vectorized=True, n_resamples=3000, method="BCa",
                          rng=np.random.default_rng(5)).confidence_interval
    assert (res.lo, res.hi) == (ref.low, ref.high) and res.method == "BCa"
    # where BCa is undefined, the percentile interval of the same resamples
    boot = np.linspace(-1.0, 3.0, 1001)

    class Undefined:
        confidence_interval = stats._resampling.ConfidenceInterval(np.nan, np.nan)
        bootstrap_distribution = boot

    monkeypatch.setattr(stats, "bootstrap", lambda *args, **kw: Undefined())
    pct = paired_difference(a, b, rng)
    assert pct.method == "percentile" and (pct.lo, pct.hi) == pytest.approx((-0.9, 2.9))


def test_markdown_tables(results):
    study, recs, summary, _ = results
    md = render(summary, "md")
    assert "## CSTR 6.5 min" in md and "| PID, Table 4" in md
    assert "paper: PID" in md and "paper: Other (2007)" in md  # mapped and paper-only rows
    assert "Convention 'integral'" in md and "t in min" in md and "RMSE C [mol/l]" in md
    assert "16/16 of 16" in md and "16 paired runs expected per controller" in md
    assert "effort [(l/min)²]" in md and "smoothness" in md
    assert "controller (median [Q1, Q3])" in md
    heads = [ln.split("|")[1].strip() for ln in md.splitlines() if ln.startswith("| controller −")]
    assert heads == ["controller − PID", "controller − PID, Table 4"]
    assert f"No interval from fewer than {MIN_PAIRS} pairs" in md
    cell = summary.comparisons[0].cell("PID")
    st = cell.criteria["ISE"]
    assert f"{st.median:.4g} [{st.q1:.3g}, {st.q3:.3g}]" in md
    # a partial folder: counts say so, and one finite run has no spread
    part = summarize(study, [r for r in recs if r["controller"] != "PID x0.5"
                             or r["seed"] == 0])
    md = render(part, "md")
    assert "1/1 of 16" in md
    x = part.comparisons[0].cell("PID x0.5").criteria["ISE"]
    assert f"{x.mean:.4g} ± —" in md and f"{x.median:.4g} [—]" in md
    assert "(n = 1 < 15)" in md  # no interval from one pair


def test_latex_and_csv_tables(results):
    _, _, summary, _ = results
    tex = render(summary, "tex")
    # means, medians, constraints (the CSTR declares two), two reference blocks
    assert tex.count(r"\begin{table}") == 5
    assert r"\toprule" in tex and r"$\pm$" in tex and "±" not in tex and "−" not in tex
    assert r"T $\le$ 470 K (hard) max [K]" in tex and "≤" not in tex
    rows = list(csv.DictReader(io.StringIO(render(summary, "csv"))))
    ours = [r for r in rows if r["kind"] == "ours"]
    assert [r["controller"] for r in ours] == ["PID", "PID, Table 4", "PID x0.5"]
    paper = [r for r in rows if r["kind"] == "paper"]
    assert [(r["controller"], r["paper"]) for r in paper] == [("PID", "PID, Table 4"),
                                                             ("Other (2007)", "")]
    assert paper[0]["ISE_mean"] == "0.0435"
    cell = summary.comparisons[0].cell("PID x0.5")
    assert float(ours[2]["ISE_mean"]) == cell.criteria["ISE"].mean  # full precision
    assert float(ours[2]["smoothness_q3"]) == cell.smoothness.q3
    assert ours[2]["expected"] == "16" and ours[2]["finite"] == "16"
    diffs = [r for r in rows if r["kind"] == "difference"]
    assert [(r["controller"], r["reference"]) for r in diffs] == [
        ("PID, Table 4", "PID"), ("PID x0.5", "PID"), ("PID", "PID, Table 4"),
        ("PID x0.5", "PID, Table 4")]
    d = summary.comparisons[0].paired[0].rows[1].differences["ISE"]
    assert float(diffs[1]["ISE_lo"]) == d.lo and diffs[1]["ISE_method"] == "BCa"
    assert diffs[1]["ISE_significant"] == str(d.significant)
    assert diffs[1]["ISE_std"] == ""  # not a column of a difference row


def test_sensitivity_figure_reads_the_summary(results, tmp_path, monkeypatch):
    from nmpcbench.report import study_figures

    study, recs, summary, out = results
    swept = replace(study, controllers=tuple(
        replace(c, sweep_key="gain_scale", sweep_value=c.params.get("gain_scale", 1.0),
                base_label="PID") for c in study.controllers if c.label != "PID, Table 4"),
        variants=(replace(study.variants[0], controllers=("PID", "PID x0.5")),))
    drawn = []
    monkeypatch.setattr(study_figures.plt.Axes, "errorbar",
                        lambda self, x, y, yerr=None, **kw: drawn.append((list(y), list(yerr))))
    study_figures.sensitivity(out, swept, recs, summary)
    comp = summary.comparisons[0]
    st = [comp.cell(c).criteria["ISE"] for c in ("PID", "PID x0.5")]
    assert drawn == [([s.mean for s in st], [s.std for s in st])]  # ddof 1, as the tables


@pytest.mark.parametrize("ref, match", [('["PID", "PDI"]', "no controller labelled 'PDI'"),
                                        ('["PID", "PID"]', "names a label twice"),
                                        ("3", "must be a string")])
def test_reference_list_is_validated(tmp_path, ref, match):
    from nmpcbench.core.errors import ConfigError

    (tmp_path / "table.csv").write_text("problem,horizon,controller,ISE\ncstr,6.5,PID,1\n")
    text = textwrap.dedent(STUDY).replace('reference = ["PID", "PID, Table 4"]',
                                          f"reference = {ref}")
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ConfigError, match=rf"s.toml: study.reference.*{match}"):
        load_study(tmp_path / "s.toml")
    one = text.replace(f"reference = {ref}", 'reference = "PID"')
    (tmp_path / "s.toml").write_text(one)
    assert load_study(tmp_path / "s.toml").reference == ("PID",)
