"""The CACC ablation as a factorial experiment: the design, the study file, the analysis.

    python studies/analysis/factorial.py design [--full] [--out studies/cacc_factorial.toml]
    nmpcbench run studies/cacc_factorial.toml --workers 2 --out results/cacc_factorial
    python studies/analysis/factorial.py analyze results/cacc_factorial \
        [--out studies/recorded/cacc_factorial.json]      # needs statsmodels

Why a factorial design. The one-at-a-time, cumulative and leave-one-out rows of
``studies/cacc_ablation.toml`` measure each option of ``robust`` against one background (the
paper, or ``robust``), so an interaction (an option that helps only together with another)
looks like "immaterial" in one background and "decisive" in the other. A factorial design
varies every option in every background and estimates the main effects and the two-option
interactions from the same runs.

The design. Seven two-level options (``OPTIONS``: the paper's value at level -1, ``robust``'s at
+1). The default is the half fraction 2^(7-1) with the generator G = ABCDEF (defining relation
I = ABCDEFG): resolution VII, so every main effect is aliased only with a six-option interaction
and every two-option interaction only with a five-option one, which we assume negligible. It
costs half of the full 2^7 (64 against 128 combinations per case) and estimates the same main
effects and two-option interactions; ``--full`` writes all 128.

The analysis (statsmodels), per case, on 0/1 success and on log ISE, with the options coded -1/+1
and every main effect and two-option interaction in the model (29 coefficients):
- success: a linear probability model (OLS) with standard errors clustered by seed (the seeds
  are paired: run i of every combination sees the same noise). It stays estimable where some
  combinations succeed or fail in every run (perfect separation, under which a logistic fit has
  no finite estimate); an effect is the change of the success probability, in percentage points,
  when the option goes from the paper's value to robust's, averaged over the design (twice the
  coefficient). A logistic fit is added where it converges without separation.
- median ISE: median (quantile 0.5) regression of log ISE, a diverged run counted above every
  finite one (the median needs only the order); an effect is the factor on the median ISE.
Every effect comes with its 95 % interval. Options are ranked by the largest |effect| they take
part in, main or interaction.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

#: (letter, name, paper's params, robust's params): -1 and +1 of each option
OPTIONS: tuple[tuple[str, str, dict[str, Any], dict[str, Any]], ...] = (
    ("A", "walk start", {"control_init": "uniform"}, {"control_init": "walk"}),
    ("B", "shifted plan", {"control_propagation": "eq7"}, {"control_propagation": "shift"}),
    ("C", "carry best", {"carry_best": False}, {"carry_best": True}),
    ("D", "prior initial states", {"state_init": "uniform"}, {"state_init": "prior"}),
    ("E", "arrival cost", {"w_prior": 0.0}, {"w_prior": 1.0}),
    ("F", "sequential coupling", {"coupling": "joint"}, {"coupling": "sequential"}),
    ("G", "noise-free predictions", {"prediction_noise": True}, {"prediction_noise": False}),
)
LETTERS = tuple(o[0] for o in OPTIONS)
CASES = (("CSTR 6.5 min", "cstr", "6.5min"), ("CSTR 15 min", "cstr", "15min"),
         ("cart and spring 16 s", "cart_spring", "16s"),
         ("quadrotor case 1 (10 s)", "quadrotor", "case1"))


def design(full: bool = False) -> np.ndarray:
    """The design matrix, one row per combination, entries -1/+1 in the order of ``OPTIONS``:
    the full 2^7, or the half fraction with G = ABCDEF (module docstring)."""
    if full:
        return np.array(list(itertools.product((-1, 1), repeat=7)), dtype=int)
    base = np.array(list(itertools.product((-1, 1), repeat=6)), dtype=int)
    return np.column_stack([base, np.prod(base, axis=1)])


def label(row: Sequence[int]) -> str:
    """``"f:1001100"``: each option's level in the order A..G (1: robust's, 0: the paper's)."""
    return "f:" + "".join("1" if v > 0 else "0" for v in row)


def parse_label(text: str) -> np.ndarray:
    return np.array([1 if ch == "1" else -1 for ch in text.removeprefix("f:")])


def study_toml(rows: np.ndarray, runs: int = 50, seed: int = 0,
               cases: Sequence[tuple[str, str, str]] = CASES) -> str:
    """The study file of the design: every combination on every case, ``runs`` paired seeds."""
    kind = "full 2^7" if len(rows) == 2**7 else "half fraction 2^(7-1), G = ABCDEF (resolution VII)"
    head = [
        "# The CACC ablation as a factorial experiment (" + kind + "), written by",
        "#   python studies/analysis/factorial.py design" + (" --full" if len(rows) == 128 else ""),
        "# Options (level -1: the paper; +1: robust): "
        + "; ".join(f"{c} {n}" for c, n, _, _ in OPTIONS) + ".",
        "# Labels f:1001100 give each option's level, A..G (1: robust's). Analysis (main",
        "# effects and two-option interactions with 95 % intervals):",
        "#   python studies/analysis/factorial.py analyze DIR",
        "# Table 2's parameters everywhere (variant = \"paper\" plus the options), Gaussian noise.",
        "",
        "[study]",
        'name = "cacc_factorial"',
        f'description = "CACC ablation as a {kind} factorial over the seven options of robust"',
        f"runs = {runs}",
        f"seed = {seed}",
        'convention = "sum"',
        "figures = []",
    ]
    for lab, plant, case in cases:
        head += ["", "[[variant]]", f'label = "{lab}"', f'plant = "{plant}"', f'case = "{case}"']
    for row in rows:
        params: dict[str, Any] = {"variant": "paper"}
        for (_, _, lo, hi), v in zip(OPTIONS, row, strict=True):
            params.update(hi if v > 0 else lo)
        body = ", ".join(f"{k} = {_toml(v)}" for k, v in params.items())
        head += ["", "[[controller]]", f'label = "{label(row)}"', 'name = "cacc"',
                 f"params = {{ {body} }}"]
    return "\n".join(head) + "\n"


def _toml(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def terms(X: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The model matrix: intercept, the seven mains, the 21 two-option products."""
    cols, names = [np.ones(len(X))], ["1"]
    for i, c in enumerate(LETTERS):
        cols.append(X[:, i])
        names.append(c)
    for i, j in itertools.combinations(range(len(LETTERS)), 2):
        cols.append(X[:, i] * X[:, j])
        names.append(LETTERS[i] + LETTERS[j])
    return np.column_stack(cols).astype(float), names


def analyze_case(X: np.ndarray, success: np.ndarray, ise: np.ndarray, seeds: np.ndarray
                 ) -> dict[str, Any]:
    """Effects of one case (module docstring). ``X`` (runs, 7) in -1/+1, ``success`` 0/1,
    ``ise`` with NaN for diverged runs, ``seeds`` the run's seed (the cluster)."""
    import statsmodels.api as sm

    M, names = terms(X)
    out: dict[str, Any] = {"runs": len(X), "success_rate": float(np.mean(success)),
                           "terms": names[1:]}
    ols = sm.OLS(success.astype(float), M).fit(cov_type="cluster",
                                               cov_kwds={"groups": seeds})
    ci = ols.conf_int(0.05)
    out["success_pp"] = {n: {"effect": 200 * ols.params[k], "lo": 200 * ci[k, 0],
                             "hi": 200 * ci[k, 1]} for k, n in enumerate(names) if k}
    out["logit"] = _logit(M, names, success)
    finite = np.isfinite(ise) & (ise > 0)
    y = np.log(np.where(finite, ise, np.nan))
    top = np.nanmax(y) if finite.any() else 0.0
    y = np.where(finite, y, top + 10.0)  # diverged: above every finite run
    qr = sm.QuantReg(y, M).fit(q=0.5, max_iter=5000)
    qci = qr.conf_int(0.05)
    out["median_ise_factor"] = {n: {"effect": math.exp(2 * qr.params[k]),
                                    "lo": math.exp(2 * qci[k, 0]),
                                    "hi": math.exp(2 * qci[k, 1])}
                                for k, n in enumerate(names) if k}
    out["ranking"] = rank(out["success_pp"])
    return out


def _logit(M: np.ndarray, names: list[str], success: np.ndarray) -> dict[str, Any] | str:
    import statsmodels.api as sm
    from statsmodels.tools.sm_exceptions import PerfectSeparationError

    if success.min() == success.max():
        return "not estimable: every run has the same outcome"
    try:
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            fit = sm.Logit(success.astype(float), M).fit(disp=0, maxiter=200)
    except (PerfectSeparationError, np.linalg.LinAlgError, Warning) as exc:
        return f"not estimable: {type(exc).__name__} (separation: some combinations always " \
               "succeed or always fail)"
    ci = fit.conf_int(0.05)
    return {n: {"log_odds": 2 * fit.params[k], "lo": 2 * ci[k, 0], "hi": 2 * ci[k, 1]}
            for k, n in enumerate(names) if k}


def rank(effects: dict[str, dict[str, float]]) -> list[dict[str, Any]]:
    """Options by the largest |effect| of a term they take part in (main or interaction)."""
    rows = []
    for c, (_, name, _, _) in zip(LETTERS, OPTIONS, strict=True):
        mine = {t: e for t, e in effects.items() if c in t}
        best = max(mine, key=lambda t: abs(mine[t]["effect"]))
        rows.append({"option": c, "name": name, "main": effects[c]["effect"],
                     "largest_term": best, "largest_effect": mine[best]["effect"]})
    return sorted(rows, key=lambda r: -abs(r["largest_effect"]))


def analyze(folder: Path) -> dict[str, Any]:
    import nmpcbench as nb

    runs = nb.load_results(folder).runs
    runs = runs[runs.controller.str.startswith("f:")]
    out: dict[str, Any] = {"design": _design_name(runs), "cases": {}}
    for case, df in runs.groupby("variant", sort=False):
        X = np.stack([parse_label(c) for c in df.controller])
        out["cases"][case] = analyze_case(X, (df.outcome == "success").to_numpy(int),
                                          df.ISE.to_numpy(float), df.seed.to_numpy())
    return out


def _design_name(runs: Any) -> str:
    n = runs.controller.nunique()
    return {128: "full 2^7", 64: "half fraction 2^(7-1), G = ABCDEF"}.get(n, f"{n} combinations")


def report(res: dict[str, Any]) -> str:
    lines = [f"Design: {res['design']}."]
    for case, r in res["cases"].items():
        lines += ["", f"### {case} ({r['runs']} runs, {100 * r['success_rate']:.0f} % success)",
                  "", "| term | success (pp) [95 % CI] | median ISE factor [95 % CI] |",
                  "|---|---|---|"]
        s, m = r["success_pp"], r["median_ise_factor"]
        order = sorted(s, key=lambda t: -abs(s[t]["effect"]))
        for t in order:
            lines.append(f"| {t} | {s[t]['effect']:+.1f} [{s[t]['lo']:+.1f}, {s[t]['hi']:+.1f}] "
                         f"| ×{m[t]['effect']:.3g} [{m[t]['lo']:.3g}, {m[t]['hi']:.3g}] |")
        lines += ["", "Ranking (largest term each option takes part in): " + "; ".join(
            f"{x['option']} {x['name']} ({x['largest_term']} {x['largest_effect']:+.1f} pp)"
            for x in r["ranking"])]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("design")
    d.add_argument("--full", action="store_true")
    d.add_argument("--runs", type=int, default=50)
    d.add_argument("--out", type=Path, default=ROOT / "studies" / "cacc_factorial.toml")
    a = sub.add_parser("analyze")
    a.add_argument("dir", type=Path)
    a.add_argument("--out", type=Path)
    args = ap.parse_args()
    if args.cmd == "design":
        args.out.write_text(study_toml(design(args.full), runs=args.runs))
        print(f"written {args.out}")
        return
    res = analyze(args.dir)
    print(report(res))
    out = args.out or args.dir / "cacc_factorial.json"
    out.write_text(json.dumps(res, indent=1))
    print(f"\nwritten to {out}")


if __name__ == "__main__":
    main()
