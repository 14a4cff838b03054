"""The per-run part of a baseline (format 2): runs, path, exact tolerance, paired tests' level.

Derived from the measurements of :mod:`.baseline_measure` (:func:`derive_tiers`):

- **runs**: every recorded run's outcome and per-run quantities
  (:func:`nmpcbench.study.baseline_runs.per_run_quantities`), and the evaluation path of the
  recorded runs (their provenance, :data:`~nmpcbench.study.baseline_runs.PATH_KEYS`);
- **exact tolerance**: the study is run a second time on the recorded path (the ``repeat``
  measurement, another process); the tolerance is :data:`EXACT_FLOOR` relative if every
  quantity of every run came out bit-identical, else ``REPEAT_MARGIN`` times the largest
  relative move measured (a repeat that changes an outcome makes the exact tier unusable: the
  recording fails);
- **paired tests' level**: ``alpha = FAMILY / n_tests`` (Bonferroni: at most a FAMILY chance that
  a check on another path raises any false alarm); the false alarms it raises on the recorded
  path measurements (other paths, same seeds) are counted in the header;
- **smallest detected shift** per cell: by simulation (:func:`~.baseline_runs.detectable_shift`),
  every recorded run's ISE times ``1 + d`` with per-run noise drawn from the log moves of the
  cell's runs on the paths that moved them; the smallest ``d`` caught with >= 95 % probability.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from nmpcbench.study.baseline import toml_value
from nmpcbench.study.baseline_measure import Measurement
from nmpcbench.study.baseline_runs import (
    RunValue,
    cells_of,
    detectable_shift,
    exact,
    n_tests,
    paired,
    path_of,
    run_values,
)

EXACT_FLOOR = 1e-9
REPEAT_MARGIN = 100.0
FAMILY = 0.01
#: the shift of a cell's median ISE that its paired test should detect with >= 95 %
#: probability; a cell that misses it is named, with the reason, in the baseline's header
GOAL = 0.02
SIM_SEED = 18


@dataclass(frozen=True)
class Tiers:
    runs: tuple[RunValue, ...]
    path: dict[str, str]
    tolerance: float
    repeat_move: float  # largest relative move on the repeat (0: bit-identical)
    repeat_values: int  # values compared on the repeat
    alpha: float
    tests: int
    false_alarms: dict[str, int]  # path -> paired tests failed on its measurement
    moved_on_paths: dict[str, int]  # path -> runs the exact tier would name
    detects: dict[tuple[str, str], float]  # cell -> smallest detected relative ISE shift
    # cell -> (moves, paths, rms, median |move|) of the per-run log moves of ISE on the paths
    noise: dict[tuple[str, str], tuple[int, int, float, float]]


def _records(m: Measurement) -> list[dict]:
    return [r for cell in m.runs.values() for r in cell.values()]


def _repeat_move(rec: dict, rep: dict) -> tuple[float, int]:
    worst, n = 0.0, 0
    for key, old in rec.items():
        new = rep.get(key)
        if new is None or new.outcome != old.outcome:
            raise RuntimeError(f"the repeat of the recorded seeds changed run {key} (missing or "
                               "another outcome): runs are not reproducible on this path, so "
                               "no exact tolerance can be set")
        for q, a in old.values.items():
            b = new.values.get(q, math.nan)
            n += 1
            if (math.isnan(a) and math.isnan(b)) or a == b:
                continue
            worst = math.inf if math.isnan(a) or math.isnan(b) else \
                max(worst, abs(a - b) / max(abs(a), abs(b)))
    return worst, n


def _noise(key, rec: dict, paths: list[dict]) -> tuple[np.ndarray, int]:
    """Per-run log moves of ISE of cell ``key`` on the paths that moved any of its runs."""
    moves = []
    for runs in paths:
        d = [math.log(runs[k].values["ISE"] / o.values["ISE"]) for k, o in rec.items()
             if k[:2] == key and k in runs and o.values.get("ISE", 0) > 0
             and runs[k].values.get("ISE", 0) > 0]
        if any(d):
            moves.append(d)
    return np.asarray([x for d in moves for x in d], float), len(moves)


def derive_tiers(measurements: Sequence[Measurement], log=print) -> Tiers:
    rec_m = next(m for m in measurements if m.role == "recorded")
    rep_m = next(m for m in measurements if m.role == "repeat")
    path_ms = [m for m in measurements if m.role == "path"]
    rec, rep = run_values(_records(rec_m)), run_values(_records(rep_m))
    base = tuple(rec[k] for k in sorted(rec))
    worst, n_values = _repeat_move(rec, rep)
    tol = EXACT_FLOOR if worst == 0 else max(EXACT_FLOOR, REPEAT_MARGIN * worst)
    tests = n_tests(base)
    alpha = FAMILY / tests
    paths = {m.path: run_values(_records(m)) for m in path_ms}
    alarms = {p: len(paired(runs, base, alpha)[0]) for p, runs in paths.items()}
    moved = {p: len({(m.comparison, m.controller, m.seed) for m in exact(runs, base, tol)})
             for p, runs in paths.items()}
    rng = np.random.default_rng(SIM_SEED)
    detects, noise = {}, {}
    for key, runs in cells_of(base).items():
        old = np.asarray([r.values.get("ISE", math.nan) for r in runs], float)
        e, n_paths = _noise(key, rec, list(paths.values()))
        noise[key] = (int(e.size), n_paths,
                      float(np.sqrt(np.mean(np.square(e)))) if e.size else 0.0,
                      float(np.median(np.abs(e))) if e.size else 0.0)
        detects[key] = detectable_shift(old, e, alpha, rng=rng)
        log(f"  {key[0]} / {key[1]}: detects a {detects[key]:.3g} shift of median ISE")
    return Tiers(base, path_of(_records(rec_m)), tol, worst, n_values, alpha, tests, alarms,
                 moved, detects, noise)


def _why_missed(t: Tiers, key) -> str:
    runs = sum(1 for r in t.runs if (r.comparison, r.controller) == key)
    if 2.0 / 2**runs >= t.alpha:
        return f"{runs} pairs cannot reach alpha: the smallest two-sided p is 2/2^{runs}"
    rms, med = t.noise[key][2:]
    return (f"the paths move its runs' log ISE by {rms:.3g} rms, median |move| {med:.3g}: "
            "the paired noise hides smaller shifts")


def detect_text(t: Tiers, key) -> str:
    d = t.detects[key]
    n, n_paths, rms, _ = t.noise[key]
    what = "no shift up to x5" if math.isnan(d) else f"a {d:.3g} relative shift"
    if not d <= GOAL:
        return (f"paired signed-rank detects {what} of every run's ISE (its median) with >= 95 % "
                f"probability at alpha {t.alpha:.3g} (misses the goal {GOAL:g}: "
                f"{_why_missed(t, key)}); simulated noise: {n} per-run log moves of ISE on "
                f"{n_paths} paths that moved the cell")
    return (f"paired signed-rank detects {what} of every run's ISE (its median) with >= 95 % "
            f"probability at alpha {t.alpha:.3g} (meets the goal {GOAL:g}); simulated "
            f"noise: {n} per-run log moves of ISE on {n_paths} paths that moved the cell "
            f"(rms {rms:.3g})")


def render_tiers(t: Tiers) -> tuple[list[str], list[str], list[str]]:
    """(header lines, top-level keys and tables before the bands, ``[[run]]`` tables)."""
    n_runs = len(t.runs)
    repeat = ("bit-identical" if t.repeat_move == 0 else
              f"largest relative move {t.repeat_move:.3g}")
    alarms = sum(t.false_alarms.values())
    how = f"the floor {EXACT_FLOOR:g}" if t.repeat_move == 0 else f"{REPEAT_MARGIN:g} x that move"
    misses = [f"{k[0]} / {k[1]} ({_why_missed(t, k)})" for k, d in t.detects.items()
              if not d <= GOAL]
    head = [
        "# Exact tier (results made on the path below, [path]): every run must keep its outcome "
        "and every",
        f"#   per-run quantity within a relative {t.tolerance:g}. Measured: the recorded seeds "
        "run again on",
        f"#   the same path (another process): {t.repeat_values} values of {n_runs} runs, "
        f"{repeat}; tolerance =",
        f"#   {how}. Runs the exact tier names on each other-path measurement",
        "#   (a reason it is used on the same path only): "
        + ", ".join(f"{p} {n}" for p, n in t.moved_on_paths.items()) + ".",
        "# Statistical tier (another path): the bands plus, per cell, a Wilcoxon signed-rank "
        "test of the",
        "#   paired per-seed changes of each quantity (moves below 1e-6 relative count as none) "
        "and an exact",
        f"#   binomial test of success flips: {t.tests} tests, each at alpha = {FAMILY:g} / "
        f"{t.tests} = {t.alpha:.3g}",
        f"#   (Bonferroni). False alarms on the other-path measurements: {alarms} of "
        f"{t.tests * len(t.false_alarms)} tests",
        "#   (" + ", ".join(f"{p} {n}" for p, n in t.false_alarms.items()) + ").",
        "#   Smallest shift of every run's ISE detected with >= 95 % probability, by "
        "simulation: [[cell]] detects;",
        f"#   cells missing the {GOAL:g} goal: {'; '.join(misses) or 'none'}.",
    ]
    top = [f"exact_tolerance = {toml_value(t.tolerance)}", f"alpha = {toml_value(t.alpha)}", "",
           "[path]", *(f"{k} = {toml_value(v)}" for k, v in t.path.items()), ""]
    for key in t.detects:
        top += ["[[cell]]", f"comparison = {toml_value(key[0])}",
                f"controller = {toml_value(key[1])}",
                f"shift = {toml_value(t.detects[key])}",
                f"detects = {toml_value(detect_text(t, key))}", ""]
    body = []
    for r in t.runs:
        vals = ", ".join(f"{k if re.fullmatch(r'[A-Za-z0-9_-]+', k) else toml_value(k)} = "
                         f"{toml_value(v)}" for k, v in r.values.items())
        body += ["[[run]]", f"comparison = {toml_value(r.comparison)}",
                 f"controller = {toml_value(r.controller)}", f"seed = {r.seed}",
                 f"outcome = {toml_value(r.outcome)}", f"values = {{ {vals} }}", ""]
    return head, top, body
