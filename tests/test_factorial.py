"""The factorial CACC ablation (studies/analysis/factorial.py): the half fraction is resolution
VII (mains and two-option interactions mutually orthogonal), the study file it writes loads,
and the analysis recovers a known interaction from synthetic paired runs."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("statsmodels")

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fac():
    spec = importlib.util.spec_from_file_location(
        "factorial", ROOT / "studies" / "analysis" / "factorial.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_half_fraction_keeps_mains_and_interactions_orthogonal(fac):
    X = fac.design()
    assert X.shape == (64, 7) and len({tuple(r) for r in X}) == 64
    assert np.all(np.prod(X, axis=1) == 1)  # I = ABCDEFG
    M, names = fac.terms(X)
    assert len(names) == 1 + 7 + 21
    np.testing.assert_array_equal(M.T @ M, 64 * np.eye(len(names)))
    assert fac.design(full=True).shape == (128, 7)


def test_labels_round_trip_and_the_study_loads(fac, tmp_path):
    from nmpcbench.study.load import load_study

    X = fac.design()
    assert all((fac.parse_label(fac.label(r)) == r).all() for r in X)
    assert len(fac.CASES) == 4
    path = tmp_path / "f.toml"
    path.write_text(fac.study_toml(X[::8], runs=2, cases=fac.CASES[:1]))  # loading builds cells
    study = load_study(path)
    assert len(study.controllers) == 8 and len(study.variants) == 1
    path.write_text(fac.study_toml(X[-1:], runs=2, cases=fac.CASES[:1]))
    robust = load_study(path).controllers[0]
    assert robust.label == "f:1111111"
    assert robust.params["w_prior"] == 1.0 and robust.params["coupling"] == "sequential"


def test_analysis_recovers_an_interaction_the_one_at_a_time_rows_miss(fac):
    # success only when A (walk start) and E (arrival cost) are both on: each alone does
    # nothing, so one-at-a-time rows from the paper see no effect of either
    X0 = fac.design()
    seeds = np.arange(50)
    X = np.repeat(X0, len(seeds), axis=0)
    s = np.tile(seeds, len(X0))
    rng = np.random.default_rng(10_000)
    p = 0.1 + 0.8 * ((X[:, 0] > 0) & (X[:, 4] > 0))
    success = (rng.random(len(X)) < p).astype(int)
    ise = np.where(success == 1, 0.01, 0.2) * np.exp(0.05 * rng.standard_normal(len(X)))
    r = fac.analyze_case(X, success, ise, s)
    ae = r["success_pp"]["AE"]  # (1 + A)(1 + E)/4 x 80 pp: 20 pp per coefficient, x2 = 40
    assert ae["lo"] < 40 < ae["hi"] and ae["lo"] > 20
    b = r["success_pp"]["B"]
    assert b["lo"] < 0 < b["hi"]
    assert {x["option"] for x in r["ranking"][:2]} == {"A", "E"}
    assert r["median_ise_factor"]["E"]["effect"] < 1  # on lowers the median ISE
