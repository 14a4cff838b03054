"""Per-run tiers of the regression check: every run of the baseline, seed by seed.

A baseline of format 2 (:mod:`.baseline_record`) holds, beside its bands, every recorded run's
outcome and per-run quantities (criteria, RMSE, effort, smoothness, clipping and constraint
violations: every numeric metric but the timings) and the evaluation path that made them
(:data:`PATH_KEYS`, from the records' provenance). The check then uses one of two tiers:

- **exact** (:func:`exact`), when the results were made on the baseline's path: every run must
  keep its outcome and every quantity must reproduce within the relative tolerance measured for
  that path (the study re-run on it), NaN matching NaN. A run that moved is named with its
  quantity, old and new value;
- **statistical** (:func:`paired`), on any other path: per cell and quantity a Wilcoxon
  signed-rank test of the paired per-seed changes (moves below the relative :data:`ZERO` count
  as none: rounding is no change), and per cell an exact binomial (McNemar) test of the
  outcome flips, each at the baseline's per-test level (Bonferroni over all of them). The
  smallest shift each cell detects is measured by simulation (:func:`detectable_shift`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from nmpcbench.core.metrics import quantities

PATH_KEYS = ("eval_path", "compiler", "compiler_version", "cflags", "casadi", "numpy", "python",
             "machine", "cpu_flags")
ZERO = 1e-6  # relative moves below this are rounding, not change (the bands' FLOOR)
LISTED = 30  # moved runs printed in full; the rest are counted


@dataclass(frozen=True)
class RunValue:
    """One run of a baseline: its outcome and per-run quantities (metric units)."""

    comparison: str
    controller: str
    seed: int
    outcome: str
    values: Mapping[str, float]

    @property
    def key(self) -> tuple[str, str, int]:
        return self.comparison, self.controller, self.seed


@dataclass(frozen=True)
class Moved:
    """A run whose outcome or quantity changed (exact tier)."""

    comparison: str
    controller: str
    seed: int
    quantity: str
    old: Any
    new: Any

    def __str__(self) -> str:
        where = f"{self.comparison} / {self.controller} / seed {self.seed} / {self.quantity}"
        if isinstance(self.old, float) and isinstance(self.new, float) and self.old \
                and math.isfinite(self.old) and math.isfinite(self.new):
            rel = f" ({(self.new - self.old) / abs(self.old):+.3g} relative)"
        else:
            rel = ""
        return f"{where}: {_fmt(self.old)} -> {_fmt(self.new)}{rel}"


@dataclass(frozen=True)
class Failure:
    """A check that failed: a band row, or a paired test that rejected "no change"
    (statistical tier)."""

    comparison: str
    controller: str
    what: str
    message: str

    def __str__(self) -> str:
        return f"{self.comparison} / {self.controller} / {self.what}: {self.message}"


def _fmt(v: Any) -> str:
    return f"{v:.10g}" if isinstance(v, float) else str(v)


# ----------------------------------------------------------------------------- from records
def per_run_quantities(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The numeric per-run metrics a baseline keeps (timings excluded: they are not
    reproducible)."""
    return {k: float(v) for k, v in sorted(metrics.items())
            if not k.startswith("time_") and isinstance(v, int | float)
            and not isinstance(v, bool)}


def run_values(records: Iterable[Mapping[str, Any]]) -> dict[tuple[str, str, int], RunValue]:
    """The records as :class:`RunValue` by (comparison, controller, seed)."""
    out = {}
    for r in records:
        rv = RunValue(str(r["variant"]), str(r["controller"]), int(r["seed"]),
                      str(r.get("outcome", r.get("status", "?"))),
                      per_run_quantities(r.get("metrics", {})))
        out[rv.key] = rv
    return out


def path_of(records: Iterable[Mapping[str, Any]]) -> dict[str, str]:
    """The evaluation path of ``records`` (:data:`PATH_KEYS` from their provenance); a key on
    which they disagree is ``"mixed: A | B"``, one they do not record ``"unrecorded"``."""
    seen: dict[str, set[str]] = {k: set() for k in PATH_KEYS}
    for r in records:
        prov = r.get("provenance", {})
        for k in PATH_KEYS:
            seen[k].add(str(prov.get(k, "unrecorded")))
    return {k: next(iter(v)) if len(v) == 1 else "mixed: " + " | ".join(sorted(v))
            for k, v in seen.items()}


def path_difference(here: Mapping[str, str], base: Mapping[str, str]) -> list[str]:
    """How the path ``here`` differs from ``base`` (empty: the same path)."""
    diff = [f"{k} {here.get(k, 'unrecorded')!r} here, {base.get(k, 'unrecorded')!r} in the "
            "baseline" for k in PATH_KEYS if here.get(k) != base.get(k)]
    diff += [f"{k} not the same in every run: {here[k]}" for k in PATH_KEYS
             if str(here.get(k, "")).startswith("mixed")]
    return diff


# ----------------------------------------------------------------------------- exact tier
def _same(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b or abs(a - b) <= tol * max(abs(a), abs(b))


def exact(now: Mapping[tuple, RunValue], base: Sequence[RunValue], tol: float, *,
          subset: bool = False) -> list[Moved]:
    """Every baseline run that moved in ``now``: missing, another outcome, or a quantity off by
    more than ``tol`` relative. ``subset``: only the runs ``now`` holds are compared (a reduced
    study, e.g. the mutation harness); runs ``now`` holds beyond the baseline are not checked."""
    moved = []
    for old in base:
        new = now.get(old.key)
        if new is None:
            if not subset:
                moved.append(Moved(*old.key, "run", "recorded", "missing"))
            continue
        if new.outcome != old.outcome:
            moved.append(Moved(*old.key, "outcome", old.outcome, new.outcome))
        for q in sorted(set(old.values) | set(new.values)):
            a, b = old.values.get(q, math.nan), new.values.get(q, math.nan)
            if not _same(a, b, tol):
                moved.append(Moved(*old.key, q, a, b))
    return moved


# ----------------------------------------------------------------------------- statistical
def stat_quantities(values: Iterable[str]) -> list[str]:
    """The quantities the paired tests cover: criteria, RMSE, effort, smoothness."""
    keys = set(values)
    rmse = sorted(k[len("rmse_"):] for k in keys if k.startswith("rmse_"))
    return [q for q in quantities(rmse, regressed=True) if q in keys]


def changes(old: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Paired changes (log ratio where every pair is positive, else the difference); pairs
    with a NaN dropped, moves below :data:`ZERO` relative set to 0."""
    ok = np.isfinite(old) & np.isfinite(new)
    a, b = old[ok], new[ok]
    if a.size and np.all(a > 0) and np.all(b > 0):
        d = np.log(b) - np.log(a)
        d[np.abs(d) <= ZERO] = 0.0
        return d
    d = b - a
    d[np.abs(d) <= ZERO * np.maximum(np.abs(a), np.abs(b))] = 0.0
    return d


def signed_rank_p(d: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p of the paired changes ``d`` (zeros dropped; 1 when
    none is left)."""
    d = d[d != 0]
    if d.size == 0:
        return 1.0
    method = "exact" if d.size <= 50 and np.unique(np.abs(d)).size == d.size else "approx"
    return float(stats.wilcoxon(d, zero_method="wilcox", method=method).pvalue)


def flip_p(old: Sequence[str], new: Sequence[str]) -> tuple[float, int, int]:
    """Exact binomial (McNemar) p of the success flips of paired runs: (p, became not
    successful, became successful)."""
    lost = sum(o == "success" and n != "success" for o, n in zip(old, new, strict=True))
    won = sum(o != "success" and n == "success" for o, n in zip(old, new, strict=True))
    if lost + won == 0:
        return 1.0, 0, 0
    return float(stats.binomtest(lost, lost + won, 0.5).pvalue), lost, won


def cells_of(base: Sequence[RunValue]) -> dict[tuple[str, str], list[RunValue]]:
    out: dict[tuple[str, str], list[RunValue]] = {}
    for rv in base:
        out.setdefault((rv.comparison, rv.controller), []).append(rv)
    return out


def n_tests(base: Sequence[RunValue]) -> int:
    """How many paired tests a statistical check makes (the Bonferroni divisor)."""
    return sum(1 + len(stat_quantities(runs[0].values)) for runs in cells_of(base).values())


def paired(now: Mapping[tuple, RunValue], base: Sequence[RunValue],
           alpha: float) -> tuple[list[Failure], int]:
    """The paired tests of ``now`` against the baseline's runs, each at level ``alpha``:
    failures and the number of tests made."""
    fails, n = [], 0
    for (comp, ctrl), runs in cells_of(base).items():
        pairs = [(o, now[o.key]) for o in runs if o.key in now]
        if not pairs:
            continue
        n += 1
        p, lost, won = flip_p([o.outcome for o, _ in pairs], [w.outcome for _, w in pairs])
        if p < alpha:
            fails.append(Failure(comp, ctrl, "paired outcome", f"{lost} runs lost and "
                                       f"{won} gained success (exact binomial p {p:.3g} < "
                                       f"{alpha:.3g})"))
        for q in stat_quantities(runs[0].values):
            n += 1
            old = np.asarray([o.values.get(q, math.nan) for o, _ in pairs], float)
            new = np.asarray([w.values.get(q, math.nan) for _, w in pairs], float)
            d = changes(old, new)
            p = signed_rank_p(d)
            if p < alpha:
                scale = " (log)" if np.all(old[np.isfinite(old)] > 0) else ""
                fails.append(Failure(comp, ctrl, f"paired {q}", f"Wilcoxon signed-rank p "
                                           f"{p:.3g} < {alpha:.3g} ({int(np.sum(d != 0))} of "
                                           f"{d.size} pairs moved, median change "
                                           f"{float(np.median(d)):+.3g}{scale})"))
    return fails, n


def detectable_shift(old: np.ndarray, noise: np.ndarray, alpha: float, *,
                     rng: np.random.Generator, reps: int = 400, power: float = 0.95,
                     grid: Sequence[float] = tuple(np.geomspace(1e-6, 4.0, 305))) -> float:
    """The smallest relative shift ``d`` of the grid (1e-6 to 4, 5 % steps) that the
    signed-rank test at ``alpha``
    detects with probability >= ``power``: new runs ``old * (1 + d) * exp(e)``, ``e`` drawn
    with replacement from ``noise`` (measured per-run log moves of the path changes; none:
    no noise). NaN if no shift of the grid is detected so often."""
    old = old[np.isfinite(old) & (old > 0)]
    noise = noise[np.isfinite(noise)]
    if old.size < 2:
        return math.nan
    lo, hi = 0, len(grid) - 1

    def detected(d: float) -> bool:
        hits = 0
        for i in range(reps):
            e = rng.choice(noise, old.size) if noise.size else np.zeros(old.size)
            hits += signed_rank_p(changes(old, old * (1 + d) * np.exp(e))) < alpha
            if hits >= power * reps or hits + reps - i - 1 < power * reps:
                break
        return hits >= power * reps

    if not detected(grid[hi]):
        return math.nan
    while lo < hi:  # detection rises with d: bisect the grid
        mid = (lo + hi) // 2
        if detected(grid[mid]):
            hi = mid
        else:
            lo = mid + 1
    return float(grid[lo])
