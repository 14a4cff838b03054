"""The 95 % intervals REPRODUCTION.md quotes (studies/analysis/intervals.py): the Wilson interval
against statsmodels, the median's order-statistic ranks against scipy's binomial and by
simulation, and the chain record -> JSON -> prose: every interval the prose quotes is the one
the script computes from the recorded tables and runs, so the prose cannot drift from them."""

import importlib.util
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PROSE = ROOT / "studies" / "REPRODUCTION.md"
RECORD = ROOT / "studies" / "recorded" / "intervals.json"


@pytest.fixture(scope="module")
def iv():
    name = "studies_analysis_intervals"
    spec = importlib.util.spec_from_file_location(
        name, ROOT / "studies" / "analysis" / "intervals.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # its dataclass looks its module up by name
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def records():
    return json.loads(RECORD.read_text())["claims"]


@pytest.fixture(scope="module")
def prose():
    return " ".join(PROSE.read_text().split())  # the prose wraps its lines anywhere


def test_wilson_matches_statsmodels(iv):
    sm = pytest.importorskip("statsmodels.stats.proportion")
    for k, n in ((0, 20), (1, 50), (4, 100), (48, 100), (13, 20), (50, 50), (100, 100)):
        np.testing.assert_allclose(iv.wilson(k, n), sm.proportion_confint(k, n, method="wilson"),
                                   rtol=0, atol=1e-12)
    lo, hi = iv.wilson(4, 100)
    assert (round(100 * lo, 1), round(100 * hi, 1)) == (1.6, 9.8)  # the review's 1.6-9.8 %
    for bad in ((5, 4), (-1, 4), (0, 0)):
        with pytest.raises(ValueError):
            iv.wilson(*bad)


def test_median_ranks_are_the_narrowest_with_95_percent_coverage(iv):
    binom = pytest.importorskip("scipy.stats").binom
    for n in range(6, 201):
        j, k, cov = iv.median_ranks(n)
        assert k == n + 1 - j
        exact = binom.cdf(n - j, n, 0.5) - binom.cdf(j - 1, n, 0.5)  # P(j <= B <= n - j)
        assert cov == pytest.approx(exact, abs=1e-12) and cov >= 0.95
        if j + 1 <= n - j:  # one rank narrower covers less than 95 %
            assert binom.cdf(n - j - 1, n, 0.5) - binom.cdf(j, n, 0.5) < 0.95
    assert iv.median_ranks(100)[:2] == (40, 61) and iv.median_ranks(20)[:2] == (6, 15)
    for n in (0, 1, 5):
        with pytest.raises(ValueError):
            iv.median_ranks(n)


def test_median_interval_covers_the_true_median_at_its_stated_rate(iv):
    rng = np.random.default_rng(10_000)
    n, trials = 20, 4000
    hits = 0
    for _ in range(trials):
        x = rng.exponential(1.0, n)
        r = iv.median_interval(np.append(x, np.nan))  # NaN is left out, as in the tables
        assert r["n"] == n and r["median"] == pytest.approx(np.median(x))
        hits += r["lo"] <= math.log(2) <= r["hi"]
    cov = iv.median_ranks(n)[2]
    assert abs(hits / trials - cov) < 4 * math.sqrt(cov * (1 - cov) / trials)


def test_the_json_holds_every_claim_and_matches_the_recorded_tables(iv, records):
    claims = list(iv.CLAIMS) + iv.ablation_claims()
    assert {c.key for c in claims} | {b.key for b in iv.BENCH_CLAIMS} == set(records), (
        "re-run studies/analysis/intervals.py")
    for c in claims:
        r = records[c.key]
        if c.metric is None:
            k, n = iv.recorded_rate(c.study, c.comparison, c.controller)
            assert (r["k"], r["n"]) == (k, n), c.key
            np.testing.assert_allclose((r["lo"], r["hi"]), iv.wilson(k, n), atol=1e-12)
        elif r["n"]:
            j, kk, _ = iv.median_ranks(r["n"])
            assert (r["j"], r["k"]) == (j, kk), c.key
            assert r["lo"] <= r["median"] <= r["hi"], c.key
            printed = iv.recorded_median(c.study, c.comparison, c.controller, c.metric)
            assert float(f"{r['median']:.4g}") == pytest.approx(printed, rel=1e-9), c.key


def test_the_benchmark_rates_match_their_json(iv, records):
    for b in iv.BENCH_CLAIMS:
        r = records[b.key]
        k, n = b.rate()
        assert (r["k"], r["n"]) == (k, n), b.key
        np.testing.assert_allclose((r["lo"], r["hi"]), iv.wilson(k, n), atol=1e-12)
    with pytest.raises(ValueError, match="entries match"):  # a selector must find one entry
        iv.BenchRate("cacc_beyond_cstr.json", ("budget", "cart"), (("scale", 0.25),)).rate()


def test_the_prose_quotes_the_computed_intervals_and_no_others(iv, records, prose):
    claims = list(iv.CLAIMS) + list(iv.BENCH_CLAIMS)
    phrases = {iv.phrase(records[c.key]) for c in claims}
    for c in claims:
        assert iv.phrase(records[c.key]) in prose, f"REPRODUCTION.md lacks {c.key}"
    table = iv.ablation_table(records)
    assert " ".join(table.split()) in prose, "the ablation table differs from the script's"
    # every interval written in this format comes from the script
    quoted = re.findall(r"\d+ % \(\d+/\d+; 95 % CI [\d.]+-[\d.]+ %\)", prose)
    quoted += re.findall(r"[\d.e+-]+ \(95 % CI [\d.e+-]+-[\d.e+-]+\)", prose)
    assert quoted and all(any(q in p or p in q for p in phrases) for q in quoted), (
        [q for q in quoted if not any(q in p or p in q for p in phrases)])
