"""95 % intervals for the success rates and medians that REPRODUCTION.md quotes.

    python studies/analysis/intervals.py RESULTS_ROOT [--out studies/recorded/intervals.json]

``RESULTS_ROOT`` holds the results folders of the studies whose medians the claims cite
(``RESULTS_ROOT/<study>``, as ``nmpcbench run studies/<study>.toml --out RESULTS_ROOT/<study>``
writes them: cacc_ablation, cstr_sensitivity, cstr_montecarlo, paper_table5, paper_table5_tuned);
a median whose study folder is
absent keeps its value in ``--out`` (so a re-recorded table of rates needs no runs).
Two intervals:

- a success rate k/n gets the Wilson score interval (the runs independent Bernoulli trials; an
  approximation whose coverage stays near 95 % down to small n, inside [0, 1] and not
  degenerate at 0/n or n/n, unlike the normal interval);
- a median of n finite runs gets the distribution-free order-statistic interval
  [x_(j), x_(n+1-j)] (1-based ranks), with j the largest rank whose coverage
  P(j <= B <= n - j), B ~ Binomial(n, 1/2), is at least 95 %. It assumes only independent runs
  from one continuous distribution; the JSON stores its exact coverage (96.5 % for n = 100).

Rates come from the recorded tables (``studies/recorded/<study>.md``, the ``k/n`` of their
success column), so they need no results folder; medians need the runs, and the JSON keeps the
two order statistics (and the median) of each, so that ``tests/test_intervals.py`` checks the
JSON against the recorded tables and REPRODUCTION.md against the JSON without re-running
anything. ``CLAIMS`` lists what the prose quotes; ``ablation_table`` writes the ablation table
of REPRODUCTION.md with an interval in every cell.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
RECORDED = ROOT / "studies" / "recorded"
LEVEL = 0.95
_Z = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson(k: int, n: int, z: float = _Z) -> tuple[float, float]:
    """Wilson score interval of a rate k/n (fractions, not %); ``z`` the normal quantile."""
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"a rate needs 0 <= k <= n and n > 0, got {k}/{n}")
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def _binom_central(n: int, j: int) -> float:
    """P(j <= B <= n - j) for B ~ Binomial(n, 1/2)."""
    return sum(math.comb(n, i) for i in range(j, n - j + 1)) / 2 ** n


def median_ranks(n: int, level: float = LEVEL) -> tuple[int, int, float]:
    """1-based ranks (j, n + 1 - j) of the order-statistic interval of a median of ``n`` values,
    and its coverage: j is the largest rank with P(x_(j) <= median <= x_(n+1-j)) >= ``level``.
    ``ValueError`` when even the sample's range covers less (n <= 5 at 95 %)."""
    if n < 1 or _binom_central(n, 1) < level:
        raise ValueError(f"no {100 * level:g} % order-statistic interval of a median of {n}")
    j = 1
    while j + 1 <= n + 1 - (j + 1) and _binom_central(n, j + 1) >= level:
        j += 1
    return j, n + 1 - j, _binom_central(n, j)


def median_interval(values: Any, level: float = LEVEL) -> dict[str, float]:
    """Median (linear, as the recorded tables) of the finite ``values`` with its order-statistic
    interval: ``{"n", "median", "lo", "hi", "j", "k", "coverage"}``."""
    xs = sorted(float(v) for v in values if math.isfinite(float(v)))
    n = len(xs)
    j, k, cov = median_ranks(n, level)
    mid = (xs[(n - 1) // 2] + xs[n // 2]) / 2
    return {"n": n, "median": mid, "lo": xs[j - 1], "hi": xs[k - 1], "j": j, "k": k,
            "coverage": cov}


# ---------------------------------------------------------------------------- recorded tables

_CELL_RATE = re.compile(r"^\s*\d+(?:\.\d+)? % \((\d+)/(\d+)\)")


def _split(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def read_table(study: str, kind: str = "means", recorded: Path = RECORDED
               ) -> dict[tuple[str, str], dict[str, str]]:
    """The cells of a recorded table, ``{(comparison, controller): {column: text}}``: ``kind``
    ``"means"`` (the first table of each comparison: runs, success, failures, means) or
    ``"medians"`` (the table whose first header is ``controller (median [Q1, Q3])``)."""
    out: dict[tuple[str, str], dict[str, str]] = {}
    section, header = None, None
    for line in (recorded / f"{study}.md").read_text().splitlines():
        if line.startswith("## "):
            section, header = line[3:].strip(), None
            continue
        if section is None or not line.startswith("|"):
            header = None
            continue
        cells = _split(line)
        if header is None:
            first = cells[0]
            wanted = (first == "controller" and "success" in cells if kind == "means"
                      else first == "controller (median [Q1, Q3])")
            header = cells if wanted else []
            continue
        if not header or set(line) <= set("|-: "):
            continue
        out[(section, cells[0])] = dict(zip(header, cells, strict=True))
    return out


def recorded_rate(study: str, comparison: str, controller: str,
                  recorded: Path = RECORDED) -> tuple[int, int]:
    """(successes, recorded runs) of a cell, read from its recorded table."""
    cell = read_table(study, "means", recorded)[(comparison, controller)]
    m = _CELL_RATE.match(cell["success"])
    if not m:
        raise ValueError(f"{study}.md, {comparison} / {controller}: no k/n in "
                         f"{cell['success']!r}")
    return int(m.group(1)), int(m.group(2))


def column(metric: str) -> str:
    """The recorded tables' column of a run metric: ``"ISE"``, ``"rmse_C"`` -> ``"RMSE C"``."""
    return "RMSE " + metric[5:] if metric.startswith("rmse_") else metric


def recorded_median(study: str, comparison: str, controller: str, metric: str = "ISE",
                    recorded: Path = RECORDED) -> float:
    """The median of a cell's ``metric`` (a run-record key) as its recorded table prints it."""
    cells = read_table(study, "medians", recorded)[(comparison, controller)]
    name = column(metric)
    col = next(c for c in cells if c == name or c.startswith(name + " ["))
    return float(cells[col].split("[")[0])


# ---------------------------------------------------------------------------- what the prose quotes


@dataclass(frozen=True)
class Claim:
    """One number REPRODUCTION.md quotes: a success rate (``metric = None``) or the median of
    ``metric`` (a run-record key: ``"ISE"``, ``"rmse_C"``) of one cell of a recorded study."""

    study: str
    comparison: str
    controller: str
    metric: str | None = None

    @property
    def key(self) -> str:
        return f"{self.study} | {self.comparison} | {self.controller} | {self.metric or 'success'}"


def _r(study: str, comparison: str, *controllers: str) -> list[Claim]:
    return [Claim(study, comparison, c) for c in controllers]


T5, ABL, CH, SENS = "paper_table5", "cacc_ablation", "choices", "cstr_sensitivity"
T5T = "paper_table5_tuned"
#: the rates and medians the argument of REPRODUCTION.md quotes (the six comparisons' own
#: tables carry theirs), each rendered by ``phrase`` where the prose uses it
CLAIMS: tuple[Claim, ...] = tuple(
    _r(T5, "CSTR 6.5 min", "CACC", "CACC (minimal)", "CACC (robust)")
    + _r(T5, "CSTR 15 min", "CACC")
    + _r(T5, "quadrotor case 1 (10 s)", "CACC (robust_blocked)", "CACC (robust)", "NMPC")
    + _r(T5, "cart and spring 16 s", "CACC (robust)", "PID", "NMPC+PF", "NMPC+EKF")
    + _r("cstr_nongaussian", "CSTR 6.5 min, Gaussian noise", "CACC", "CACC (robust)")
    + _r("cstr_nongaussian", "CSTR 6.5 min, uniform noise", "CACC", "CACC (robust)")
    + _r(CH, "CSTR 6.5 min", "CACC (robust)", "NMPC+EKF", "PID")
    + _r(CH, "CSTR 6.5 min, C_ref = 0.08", "CACC (robust)", "NMPC+EKF", "PID")
    + _r(CH, "CSTR 6.5 min, C_ref = 0.12", "CACC (robust)", "NMPC+EKF", "PID")
    + _r(CH, "CSTR 15 min, 0.10/0.12/0.10", "CACC (robust)")
    + _r(CH, "quadrotor case 2, sigma_v in rad", "NMPC+EKF", "PID")
    + _r(CH, "cart and spring 16 s, |u| <= 4.5 N", "NMPC+EKF", "PID")
    + _r(CH, "cart and spring 16 s, |u| <= 30 N", "NMPC+EKF", "PID")
    + _r(SENS, "CSTR 6.5 min", "CACC w_TE=20.0", "CACC (robust) w_CE=10.0")
    + [Claim(SENS, "CSTR 6.5 min", f"CACC (robust) {v}", "effort")
       for v in ("w_TE=5.0", "w_TE=1.0", "w_TE=20.0", "w_CE=0.1", "w_CE=10.0", "w_CS=1.0",
                 "w_CS=0.01", "T_p=5", "T_p=20", "sigma_v=0.003", "sigma_v=0.03", "N_t=1",
                 "N_t=10")]
    + [Claim(SENS, "CSTR 6.5 min", f"CACC (robust) {v}", "smoothness")
       for v in ("w_TE=1.0", "w_TE=20.0")]
    + [Claim(SENS, "CSTR 6.5 min", f"CACC (robust) {v}", "ISE") for v in ("w_CS=0.01", "w_CS=1.0")]
    # the six comparisons' prose
    + [Claim(T5, "CSTR 6.5 min", c, "ISE") for c in ("CACC", "CACC (minimal)")]
    + [Claim(T5, "CSTR 15 min", c, "ISE") for c in ("CACC", "CACC (minimal)")]
    + [Claim(T5T, "CSTR 15 min", "CACC (minimal)", "ISE")]
    # Fig. 5: the ends of the median-ISE ranges the prose gives
    + [Claim(SENS, "CSTR 6.5 min", c, "ISE") for c in (
        "CACC sigma_v=0.03", "CACC w_CE=10.0", "CACC (robust) w_TE=20.0",
        "CACC (robust) w_CE=10.0")]
    + _r(T5, "CSTR 15 min", "CACC (robust)", "CACC (robust_blocked)")
    + _r(T5, "cart and spring 6 s", "PID (Table 4)")
    + _r(T5, "cart and spring 16 s", "PID (Table 4)")
    + _r(T5, "quadrotor case 2 (10 s)", "NMPC (oracle)", "NMPC+EKF")
    # the equal-tuning sections: each changed cell before (untuned) and after (tuned)
    + _r(T5, "cart and spring 16 s", "PF-MPC", "CACC", "CACC (minimal)", "CACC (robust_blocked)")
    + _r(T5, "CSTR 15 min", "MPPI", "PF-MPC", "CACC (minimal)")
    + _r(T5T, "CSTR 6.5 min", "CACC")
    + _r(T5T, "cart and spring 16 s", "PID", "NMPC+PF", "PF-MPC", "CACC", "CACC (minimal)",
         "CACC (robust)", "CACC (robust_blocked)")
    + _r(T5T, "quadrotor case 1 (10 s)", "CACC (robust)", "PID")
    + _r(T5, "quadrotor case 1 (10 s)", "PID")
    + _r(T5T, "CSTR 15 min", "MPPI", "PF-MPC", "CACC (minimal)")
    + _r(T5, "quadrotor case 2 (10 s)", "NMPC+PF")
    + _r(T5T, "quadrotor case 2 (10 s)", "NMPC+PF")
    # the benchmarks: benchmarks.md untuned (re-recorded with the LQR-law defaults) and the
    # screening (old defaults, not re-recorded)
    + _r("benchmarks", "cart-pole stabilize", "CACC (robust)", "PF-MPC")
    + _r("benchmarks", "cart-pole swing-up", "CACC (robust)")
    + _r("benchmarks", "Van de Vusse set point", "MPPI")
    + _r("benchmarks", "quadruple tank minimum phase", "CACC", "CACC (robust)")
    + _r("benchmarks", "quadruple tank non-minimum phase", "PID")
    + _r("benchmarks_tuned", "cart-pole stabilize", "CACC (robust)")
    + _r("benchmarks_tuned", "Van de Vusse set point", "MPPI")
    + _r("benchmarks", "cart-pole swing-up", "CACC")
    # the success-first study: every cell below 80 % untuned in benchmarks.md, tuned
    + _r("benchmarks_tuned_success", "cart-pole stabilize", "CACC (robust)", "MPPI", "PF-MPC")
    + _r("benchmarks_tuned_success", "cart-pole swing-up", "CACC", "CACC (robust)", "MPPI",
         "PF-MPC", "LQR")
    + _r("benchmarks_tuned_success", "Van de Vusse set point", "CACC", "CACC (robust)", "MPPI",
         "PF-MPC", "PID")
    + _r("benchmarks_tuned_success", "quadruple tank minimum phase", "CACC", "CACC (robust)",
         "MPPI", "PF-MPC")
    + _r("benchmarks_tuned_success", "quadruple tank non-minimum phase", "CACC", "CACC (robust)",
         "PID")
    + [Claim(ABL, "CSTR 6.5 min", "robust w/o control_init walk", "ISE"),
       Claim(ABL, "CSTR 6.5 min", "robust", "ISE"),
       Claim("cstr_montecarlo", "CSTR 6.5 min", "CACC", "rmse_C")]
)

@dataclass(frozen=True)
class BenchRate:
    """A success rate REPRODUCTION.md quotes from a benchmark's JSON (``benchmarks/results/``):
    the entry at ``path`` (keys from the top; a list is searched for the one entry whose fields
    match ``where``, dotted names reaching into ``params``), its ``runs`` and ``success_rate``."""

    file: str
    path: tuple[str, ...]
    where: tuple[tuple[str, Any], ...] = ()

    @property
    def key(self) -> str:
        sel = ", ".join(f"{k}={v}" for k, v in self.where)
        return f"{self.file} | {'/'.join(self.path)}" + (f" | {sel}" if sel else "") + " | success"

    def entry(self, root: Path = ROOT) -> dict[str, Any]:
        node: Any = json.loads((root / "benchmarks" / "results" / self.file).read_text())
        for part in self.path:
            node = node[part]
        if isinstance(node, list):
            def field(e: dict[str, Any], name: str) -> Any:
                for part in name.split("."):
                    e = e.get(part, {}) if isinstance(e, dict) else {}
                return e
            hits = [e for e in node if all(field(e, k) == v for k, v in self.where)]
            if len(hits) != 1:
                raise ValueError(f"{self.key}: {len(hits)} entries match, need one")
            node = hits[0]
        return node

    def rate(self, root: Path = ROOT) -> tuple[int, int]:
        """(successes, runs) of the entry."""
        e = self.entry(root)
        n = int(e["runs"])
        k = round(float(e["success_rate"]) * n)
        if not math.isclose(k / n, float(e["success_rate"]), abs_tol=1e-12):
            raise ValueError(f"{self.key}: success_rate {e['success_rate']} is no k/{n}")
        return k, n


_BEYOND = "cacc_beyond_cstr.json"
#: the rates of "CACC beyond the CSTR" (benchmarks/cacc_beyond_cstr.py's JSON)
BENCH_CLAIMS: tuple[BenchRate, ...] = (
    BenchRate(_BEYOND, ("budget", "quadrotor"), (("params.variant", "robust"), ("scale", 4.0))),
    BenchRate(_BEYOND, ("budget", "quadrotor"), (("params.variant", "robust"), ("scale", 16.0))),
    BenchRate(_BEYOND, ("mppi", "quadrotor"), (("params.samples", 800),)),
    BenchRate(_BEYOND, ("mppi", "quadrotor"), (("params.samples", 3200),)),
    BenchRate(_BEYOND, ("control_horizon",), (("params.T_c", 5),)),
    BenchRate(_BEYOND, ("control_horizon",), (("params.T_c", 6),)),
    BenchRate(_BEYOND, ("control_horizon",), (("params.T_c", 7),)),
    BenchRate(_BEYOND, ("control_horizon",), (("params.T_c", 8),)),
    BenchRate(_BEYOND, ("before_after", "quadrotor", "robust_blocked")),
    BenchRate(_BEYOND, ("budget", "quadrotor"),
              (("params.variant", "robust_blocked"), ("scale", 0.25))),
    BenchRate(_BEYOND, ("estimate", "estimator"), (("params.estimator", "true"),)),
    BenchRate(_BEYOND, ("before_after", "cart", "robust, estimator pf")),
    BenchRate(_BEYOND, ("estimate", "estimator"), (("params.estimator", "ekf"),)),
    BenchRate(_BEYOND, ("budget", "cart"), (("params.variant", "robust"), ("scale", 0.25))),
    BenchRate(_BEYOND, ("budget", "cart"), (("params.variant", "robust"), ("scale", 0.0625))),
    BenchRate(_BEYOND, ("estimate", "w_EE"), (("params.w_EE", 3.0),)),
    BenchRate(_BEYOND, ("estimate", "w_EE"), (("params.w_EE", 1.0),)),
    BenchRate(_BEYOND, ("mppi", "cart"), (("params.samples", 3200), ("params.estimator", "auto"))),
    BenchRate(_BEYOND, ("mppi", "cart"), (("params.samples", 200), ("params.estimator", "auto"))),
    BenchRate(_BEYOND, ("mppi", "cart"), (("params.samples", 50), ("params.estimator", "pf"))),
    BenchRate(_BEYOND, ("mppi", "cart"), (("params.samples", 3200), ("params.estimator", "pf"))),
)


def bench_record(claim: BenchRate) -> dict[str, Any]:
    """The interval of a benchmark rate, in the form of a rate claim's record."""
    k, n = claim.rate()
    lo, hi = wilson(k, n)
    return {"study": claim.file, "comparison": "/".join(claim.path),
            "controller": dict(claim.where), "metric": None, "k": k, "n": n, "lo": lo,
            "hi": hi}


#: the ablation table of REPRODUCTION.md: its rows (cacc_ablation.md's controllers) and columns
ABLATION_ROWS = (
    "paper", "minimal", "paper + control_init walk", "paper + shift", "paper + carry_best",
    "paper + state_init prior", "paper + w_prior 1", "paper + sequential",
    "paper + no prediction noise", "C2 (+ shift)", "C3 (+ carry_best)",
    "C4 (+ state_init prior)", "C5 (+ w_prior 1)", "C6 (+ sequential)", "robust",
    "robust w/o control_init walk", "robust w/o shift", "robust w/o carry_best",
    "robust w/o state_init prior", "robust w/o w_prior", "robust w/o sequential",
    "robust_blocked")
ABLATION_CASES = ("CSTR 6.5 min", "CSTR 15 min", "cart and spring 16 s",
                  "quadrotor case 1 (10 s)")


def ablation_claims() -> list[Claim]:
    """A rate and a median ISE per cell of the ablation table."""
    return [Claim(ABL, case, row, metric) for row in ABLATION_ROWS for case in ABLATION_CASES
            for metric in (None, "ISE")]


def _pct(x: float) -> str:
    """A rate in % with one decimal (``"1.6"``, ``"79.0"``), ``"100"`` and ``"0"`` bare."""
    t = f"{100 * x:.1f}"
    return t[:-2] if t in ("0.0", "100.0") else t


def _num(x: float) -> str:
    """A median or a bound: whole numbers from 100 up, else three significant digits
    (``"1698"``, ``"69.4"``, ``"0.0110"``)."""
    if abs(x) >= 100:
        return f"{x:.0f}"
    return f"{x:#.3g}".rstrip(".")


def phrase(rec: dict[str, Any]) -> str:
    """How the prose quotes a claim: ``"4 % (4/100; 95 % CI 1.6-9.8 %)"`` for a rate,
    ``"0.00975 (95 % CI 0.00974-0.00976)"`` for a median."""
    if rec["metric"] is None:
        return (f"{rec['k'] * 100 / rec['n']:.0f} % ({rec['k']}/{rec['n']}; 95 % CI "
                f"{_pct(rec['lo'])}-{_pct(rec['hi'])} %)")
    return f"{_num(rec['median'])} (95 % CI {_num(rec['lo'])}-{_num(rec['hi'])})"


def cell(rate: dict[str, Any], med: dict[str, Any]) -> str:
    """An ablation-table cell: ``"4 [1.6, 9.8] %; 0.174 [0.141, 0.213]"``."""
    s = f"{rate['k'] * 100 / rate['n']:.0f} [{_pct(rate['lo'])}, {_pct(rate['hi'])}] %"
    if med.get("n", 0) == 0:
        return s + "; —"
    return s + f"; {_num(med['median'])} [{_num(med['lo'])}, {_num(med['hi'])}]"


def ablation_table(records: dict[str, dict[str, Any]]) -> str:
    """The ablation table of REPRODUCTION.md from the computed intervals."""
    lines = ["| row | " + " | ".join(ABLATION_CASES) + " |",
             "|---|" + "---|" * len(ABLATION_CASES)]
    for row in ABLATION_ROWS:
        cells = [cell(records[Claim(ABL, c, row).key], records[Claim(ABL, c, row, "ISE").key])
                 for c in ABLATION_CASES]
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def compute(claim: Claim, results_root: Path | None, recorded: Path = RECORDED
            ) -> dict[str, Any]:
    """The interval of one claim: a rate from its recorded table, a median from the runs in
    ``results_root / claim.study``."""
    rec: dict[str, Any] = {"study": claim.study, "comparison": claim.comparison,
                           "controller": claim.controller, "metric": claim.metric}
    if claim.metric is None:
        k, n = recorded_rate(claim.study, claim.comparison, claim.controller, recorded)
        lo, hi = wilson(k, n)
        return {**rec, "k": k, "n": n, "lo": lo, "hi": hi}
    if results_root is None:
        raise ValueError(f"{claim.key}: a median needs the results folder of {claim.study}")
    from nmpcbench.study.summary import value

    recs = [r for r in _records(results_root / claim.study)
            if (r.get("variant"), r.get("controller")) == (claim.comparison, claim.controller)]
    if not recs:
        raise ValueError(f"{claim.key}: no runs in {results_root / claim.study}")
    # the recorded tables' rule: a run's value counts if the run ended, neither diverged nor
    # errored, and the value is finite
    vals = [v for v in (value(r, claim.metric) for r in recs) if math.isfinite(v)]
    if not vals:
        return {**rec, "n": 0}
    return {**rec, **median_interval(vals)}


@cache
def _records(folder: Path) -> tuple[dict[str, Any], ...]:
    import nmpcbench as nb

    return nb.load_results(folder).records


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path, help="folder holding RESULTS/<study> for the claims")
    ap.add_argument("--out", type=Path, default=RECORDED / "intervals.json")
    args = ap.parse_args()
    claims = list(dict.fromkeys(CLAIMS + tuple(ablation_claims())))
    old = json.loads(args.out.read_text())["claims"] if args.out.exists() else {}
    records = {}
    for c in claims:
        if c.metric is not None and not (args.results / c.study).is_dir() and c.key in old:
            # the runs are not here: keep the recorded median (the test still checks it
            # against the recorded table)
            print(f"{c.key}: kept from {args.out} (no {args.results / c.study})")
            records[c.key] = old[c.key]
        else:
            records[c.key] = compute(c, args.results)
    for b in BENCH_CLAIMS:
        records[b.key] = bench_record(b)
    for c in CLAIMS + BENCH_CLAIMS:
        print(f"{c.key}: {phrase(records[c.key])}")
    print("\n" + ablation_table(records))
    args.out.write_text(json.dumps(
        {"command": "python studies/analysis/intervals.py RESULTS_ROOT", "level": LEVEL,
         "claims": records}, indent=1) + "\n")
    print(f"\nwritten to {args.out}")


if __name__ == "__main__":
    main()
