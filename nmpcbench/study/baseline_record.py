"""Record a regression baseline from measurements: ``nmpcbench baseline STUDY.toml --out FILE``.

CI re-runs the study's own seeds, so what may legitimately move a statistic there is the
evaluation path (compiled or interpreted CasADi, other compiler flags, another machine's
rounding), not the noise. Three sets of measurements, each a complete run of the study into its
own folder (in parallel, one process per run):

- **recorded**: the study's seeds on the default path; its statistics are the baseline values;
- **paths**: the same seeds on each alternative path (:data:`DEFAULT_PATHS`): ``interpreted`` /
  ``compiled`` (``NMPCBENCH_EVAL_PATH``), ``cflags=FLAGS`` (``NMPCBENCH_CFLAGS``, see
  :mod:`nmpcbench.compute.codegen`) and ``ulp=K`` (every variant's initial state moved by K
  units in the last place: the rounding difference another machine's libm would make, also in
  cells whose code no compiler flag touches). A path whose runs of a cell are bit-identical to
  the recorded ones says nothing new about that cell; the others are its *effective* paths;
- **seeds**: the study on other base seeds (:data:`DEFAULT_SEEDS`), default path: how far each
  statistic moves when every run is a fresh draw.

How a band is derived (:func:`derive`; the file header says it again, with the numbers):

- a cell is **smooth** when on every path every run kept its outcome and moved by at most
  :data:`SMOOTH` relative in every quantity (rounding stays rounding: PID, NMPC, MPPI and PF-MPC
  drift ~1e-15..1e-11). Its counts must match exactly and its statistics within the relative
  :data:`FLOOR`, far above the measured drift and far below any behaviour change;
- otherwise the cell is **chaotic** (the closed loop amplifies rounding, as CACC's colony does):
  - counts (every outcome, finite runs) get a binomial band, the tighter of two: the central
    1 - :data:`ALPHA` range of Binomial(runs, p), p anywhere in the 95 % Clopper-Pearson
    interval of the outcome's rate pooled over the recorded and the seed runs (a path change at
    most redraws a run), and the recorded count +- the runs that may flip (the 1 - ALPHA/2
    quantile of Binomial(runs, q), q the 95 % upper bound of the rate at which the recorded
    runs changed outcome on the effective paths); always including the counts the paths gave;
  - a statistic (in log scale when it and every run's value are positive, else linear) gets
    ``tol = max(FLOOR, t(m) * path_rms, t(b) * kappa * sqrt(2) * seed_sd)``: ``path_rms`` is the
    RMS of its move on the m effective paths; ``seed_sd`` its standard deviation over the b + 1
    base seeds; ``kappa`` the quantity's measured *redraw fraction* in the cell: the RMS move
    of one run on the effective paths over sqrt(2) times the standard deviation of a run across
    all seeds (0: rounding stays rounding, 1: a path change redraws the run), so ``kappa *
    sqrt(2) * seed_sd`` is the statistic's path move predicted from its seed spread. t(k) is
    Student's t quantile 1 - ALPHA/2 with k degrees of freedom (a prediction bound of one more
    path);
  - where a path changed a run's outcome, a run may land in another regime (a CACC run that
    quenches has 200 times the ISE of one that does not): a mean then moves as between seeds,
    so its kappa is at least 1; the median, which one run moves by one rank only, keeps the
    measured kappa and is always checked in such cells;
- ``recorded`` must equal the runs the study expects; medians are checked beside means where
  the distribution is heavy-tailed (the mean outside [Q1, Q3] in the recorded or a seed run)
  or outcomes flip;
  a statistic undefined (NaN) in every measurement must stay NaN; one that is NaN in some
  measurements and a number in others is not checked (its cell's counts are).

Beside the bands, the file holds every recorded run, its evaluation path, the exact tier's
tolerance (measured on a ``repeat`` of the recorded seeds) and the paired tests' level, derived
by :mod:`.baseline_tiers` (format 2; the check's two tiers are :mod:`.baseline_runs`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from nmpcbench.core.metrics import quantities as metric_quantities
from nmpcbench.study.baseline import Row, toml_value
from nmpcbench.study.baseline_measure import (
    DEFAULT_PATHS,
    DEFAULT_SEEDS,
    Measurement,
    check_path,
    measure,
)
from nmpcbench.study.baseline_tiers import Tiers, derive_tiers, render_tiers
from nmpcbench.study.summary import Cell, Comparison, value

__all__ = ["ALPHA", "DEFAULT_PATHS", "DEFAULT_SEEDS", "FLOOR", "SMOOTH", "check_path",
           "derive", "measure", "record", "render"]

FLOOR = 1e-6
SMOOTH = 1e-9
ALPHA = 1e-3


# ----------------------------------------------------------------------------- deriving
def quantities(comp: Comparison) -> list[str]:
    """What the baseline checks per cell: criteria, RMSE of unmeasured states, effort and
    smoothness."""
    return metric_quantities(comp.estimated, regressed=True)


def _t(dof: int) -> float:
    return float(stats.t.ppf(1 - ALPHA / 2, dof)) if dof > 0 else math.inf


def _binomial_band(k: int, n: int, runs: int) -> tuple[int, int, float, float]:
    p_lo = float(stats.beta.ppf(0.025, k, n - k + 1)) if k > 0 else 0.0
    p_up = float(stats.beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
    lo = int(stats.binom.ppf(ALPHA / 2, runs, p_lo))
    hi = int(stats.binom.ppf(1 - ALPHA / 2, runs, p_up))
    return lo, hi, p_lo, p_up


@dataclass(frozen=True)
class CellMeasure:
    """What the paths did to one cell."""

    effective: int  # paths that changed any of its runs
    changed_by: tuple[str, ...]  # those paths
    flips: int  # (run, path) pairs whose outcome changed
    largest_move: float  # largest relative move of a run's quantity on any path
    smooth: bool


def _cell_measure(key, rec: Measurement, paths: list[Measurement], qs: list[str]) -> CellMeasure:
    base = rec.runs.get(key, {})
    flips, largest, changed_by = 0, 0.0, []
    for m in paths:
        runs, changed = m.runs.get(key, {}), False
        for s, r0 in base.items():
            r = runs.get(s)
            if r is None:
                continue
            flips += r["outcome"] != r0["outcome"]
            changed |= r["outcome"] != r0["outcome"]
            for q in qs:
                a, b = value(r, q), value(r0, q)
                if math.isnan(a) != math.isnan(b):
                    changed, largest = True, math.inf
                elif not math.isnan(a) and a != b:
                    changed = True
                    largest = max(largest, abs(a - b) / max(abs(b), 1e-300))
        if changed:
            changed_by.append(m.path)
    return CellMeasure(len(changed_by), tuple(changed_by), flips, largest,
                       flips == 0 and largest <= SMOOTH)


def _count_rows(key, cell: Cell, rec, paths, seeds, cm: CellMeasure) -> list[Row]:
    comp, ctrl = key
    rows = [Row(comp, ctrl, "recorded", "", float(cell.expected), float(cell.expected),
                float(cell.expected), "exact: every expected run must be recorded")]
    pooled = [rec, *seeds]
    flip, q_up, n_flip = _flip_bound(cm, cell.expected)
    kinds = {"success", "diverged", "error"}
    for m in [rec, *paths, *seeds]:
        kinds |= set(m.summary.comparison(comp).cell(ctrl).outcomes)
    for kind, q in [("outcome", k) for k in sorted(kinds)] + [("finite", "")]:
        def count(m: Measurement, kind=kind, q=q) -> int:
            c = m.summary.comparison(comp).cell(ctrl)
            return c.finite if kind == "finite" else c.outcomes.get(q, 0)

        x0 = count(rec)
        if cm.smooth:
            rows.append(Row(comp, ctrl, kind, q, float(x0), float(x0), float(x0),
                            "exact: smooth cell (no path changed an outcome)"))
            continue
        k = sum(count(m) for m in pooled)
        n = sum(m.summary.comparison(comp).cell(ctrl).recorded for m in pooled)
        lo, hi, p_lo, p_up = _binomial_band(k, n, cell.expected)
        lo, hi = max(lo, x0 - flip), min(hi, x0 + flip)
        on_paths = [count(m) for m in paths]
        lo, hi = min([lo, x0, *on_paths]), max([hi, x0, *on_paths])
        rows.append(Row(comp, ctrl, kind, q, float(x0), float(lo), float(hi),
                        f"binomial: p in [{p_lo:.3g}, {p_up:.3g}] (Clopper-Pearson 95 % of "
                        f"{k}/{n} runs), central {1 - ALPHA:.4g} of Binomial({cell.expected}, p)"
                        f"; at most {flip} runs flip (rate <= {q_up:.3g}: {cm.flips} of "
                        f"{n_flip} runs on the paths); with the paths' counts"))
    return rows


def _flip_bound(cm: CellMeasure, runs: int) -> tuple[int, float, int]:
    """How many of ``runs`` may change outcome on a new path: the 1 - ALPHA/2 quantile of
    Binomial(runs, q_up), q_up the 95 % Clopper-Pearson upper bound of the measured flip rate
    (flips of the recorded runs on the effective paths). Returns (bound, q_up, trials)."""
    n = max(cm.effective, 1) * runs
    q_up = float(stats.beta.ppf(0.975, cm.flips + 1, n - cm.flips)) if cm.flips < n else 1.0
    return int(stats.binom.ppf(1 - ALPHA / 2, runs, q_up)), q_up, n


def _heavy(key, q: str, pooled: list[Measurement]) -> bool:
    for m in pooled:
        st = m.summary.comparison(key[0]).cell(key[1]).stat(q)
        if st.n >= 2 and not st.q1 <= st.mean <= st.q3:
            return True
    return False


def _moves(key, q: str, g, rec: Measurement, paths: list[Measurement], v0: float,
           vp: list[float]) -> tuple[list[float], list[float]]:
    """Per-run moves of ``q`` (scale ``g``) on the paths that changed the cell, and the moves of
    the cell statistic (``vp`` against ``v0``) on those paths."""
    base = rec.runs.get(key, {})
    moves, cell_moves = [], []
    for m, v in zip(paths, vp, strict=True):
        runs = m.runs.get(key, {})
        a = np.asarray([value(runs[s], q) for s in base if s in runs], float)
        b = np.asarray([value(r0, q) for s, r0 in base.items() if s in runs], float)
        ok = np.isfinite(a) & np.isfinite(b)
        if np.any(a[ok] != b[ok]) or v != v0:
            moves += list(g(a[ok]) - g(b[ok]))
            cell_moves.append(float(g(v) - g(v0)))
    return moves, cell_moves


@dataclass(frozen=True)
class _Scale:
    """Where a statistic's moves are measured: log for a positive quantity (relative moves),
    else linear; ``floor`` the smallest tolerance on that scale."""

    log: bool
    floor: float

    def g(self, x: Any) -> Any:
        return np.log(x) if self.log else np.asarray(x, float)

    @property
    def name(self) -> str:
        return " (log)" if self.log else ""


def _scale(every: np.ndarray, per_run: np.ndarray, v0: float) -> _Scale:
    log = bool(np.all(every > 0) and np.all(per_run > 0))
    return _Scale(log, FLOOR if log else FLOOR * abs(v0))


def _smooth_tolerance(cm: CellMeasure, sc: _Scale) -> tuple[float, str]:
    """A smooth cell (no run moved on the paths beyond rounding): the floor."""
    return sc.floor, (f"{'relative' if sc.log else 'absolute'} floor {FLOOR:g}"
                      f"{'' if sc.log else ' x |value|'}: smooth cell (largest relative "
                      f"move of a run on the paths {cm.largest_move:.2g})")


def _kappa(moves: list[float], per_run: np.ndarray, sc: _Scale, cm: CellMeasure, kind: str
           ) -> tuple[float, str]:
    """How far a run moves on a new path, against the spread of the runs (at least 1 for a
    mean when outcomes flip on the paths), and what the basis says about it."""
    run_var = float(np.var(sc.g(per_run), ddof=1)) if per_run.size > 1 else 0.0
    kappa = float(np.sqrt(np.mean(np.square(moves)) / (2 * run_var))) \
        if moves and run_var else 0.0
    if cm.flips and kind == "mean":  # a run may land in another regime (quench ...)
        return max(kappa, 1.0), "; outcomes flip on the paths: kappa >= 1"
    return kappa, ""


def _measured_tolerance(key, q: str, kind: str, rec: Measurement, paths: list[Measurement],
                        seeds: list[Measurement], cm: CellMeasure, sc: _Scale,
                        values: tuple[float, list[float], list[float]], per_run: np.ndarray
                        ) -> tuple[float, str]:
    """The tolerance of a cell that moved on the paths: the largest of the floor, the paths'
    own moves (``direct``) and the seed model (``model``), with its basis."""
    v0, vp, vs = values
    moves, cell_moves = _moves(key, q, sc.g, rec, paths, v0, vp)
    path_rms = float(np.sqrt(np.mean(np.square(cell_moves)))) if cell_moves else 0.0
    kappa, why = _kappa(moves, per_run, sc, cm, kind)
    seed_sd = float(np.std(sc.g(np.asarray(vs)), ddof=1))
    direct = _t(len(cell_moves)) * path_rms
    model = _t(len(seeds)) * kappa * math.sqrt(2) * seed_sd
    tol = max(sc.floor, direct, model)
    if tol == model:
        return tol, (f"t({len(seeds)}) x kappa {kappa:.3g} x sqrt(2) x seed sd {seed_sd:.3g}"
                     f"{sc.name}; path rms {path_rms:.3g}{why}")
    if tol == direct:
        return tol, (f"t({len(cell_moves)}) x path rms {path_rms:.3g}{sc.name}; kappa "
                     f"{kappa:.3g}, seed sd {seed_sd:.3g}{why}")
    return tol, f"floor {FLOOR:g}{sc.name}: the measured moves are smaller"


def _finite_runs(key, q: str, measurements: list[Measurement]) -> np.ndarray:
    """``q`` of every finite run of the cell in ``measurements``."""
    runs = [r for m in measurements for r in m.runs.get(key, {}).values()]
    per_run = np.asarray([value(r, q) for r in runs])
    return per_run[np.isfinite(per_run)]


def _stat_row(key, q: str, kind: str, rec: Measurement, paths: list[Measurement],
              seeds: list[Measurement], cm: CellMeasure) -> Row | None:
    comp, ctrl = key

    def stat(m: Measurement) -> float:
        return float(getattr(m.summary.comparison(comp).cell(ctrl).stat(q), kind))

    v0, vp, vs = stat(rec), [stat(m) for m in paths], [stat(m) for m in [rec, *seeds]]
    every = np.asarray([v0, *vp, *vs])
    if np.all(np.isnan(every)):
        return Row(comp, ctrl, kind, q, math.nan, math.nan, math.nan,
                   "undefined in every measurement: must stay NaN")
    if np.any(np.isnan(every)):
        return None
    per_run = _finite_runs(key, q, [rec, *seeds])
    sc = _scale(every, per_run, v0)
    tol, basis = (_smooth_tolerance(cm, sc) if cm.smooth else
                  _measured_tolerance(key, q, kind, rec, paths, seeds, cm, sc, (v0, vp, vs),
                                      per_run))
    lo, hi = (v0 * math.exp(-tol), v0 * math.exp(tol)) if sc.log else (v0 - tol, v0 + tol)
    return Row(comp, ctrl, kind, q, v0, lo, hi, basis)


def derive(measurements: Sequence[Measurement]) -> tuple[list[Row], dict[tuple, CellMeasure]]:
    """The baseline rows from the measurements (see the module docstring)."""
    rec = next(m for m in measurements if m.role == "recorded")
    paths = [m for m in measurements if m.role == "path"]
    seeds = [m for m in measurements if m.role == "seed"]
    rows: list[Row] = []
    measures = {}
    for comp in rec.summary.comparisons:
        qs = quantities(comp)
        for cell in comp.cells:
            key = (comp.label, cell.controller)
            cm = measures[key] = _cell_measure(key, rec, paths, qs)
            rows += _count_rows(key, cell, rec, paths, seeds, cm)
            for q in qs:
                heavy = cm.flips > 0 or _heavy(key, q, [rec, *seeds])
                kinds = ["mean"] + (["median"] if heavy else [])
                for kind in kinds:
                    row = _stat_row(key, q, kind, rec, paths, seeds, cm)
                    if row is not None:
                        rows.append(row)
    return rows, measures


# ----------------------------------------------------------------------------- writing
def render(measurements: Sequence[Measurement], rows: Sequence[Row],
           measures: dict[tuple, CellMeasure], *, study_file: str, command: str,
           tiers: Tiers) -> str:
    """The baseline file: a header that says how every band and tolerance was obtained, the
    path and cells, the rows, then the runs."""
    rec = next(m for m in measurements if m.role == "recorded")
    paths = [m.path for m in measurements if m.role == "path"]
    seeds = [m.seed for m in measurements if m.role == "seed"]
    s = rec.summary
    t_head, t_top, t_body = render_tiers(tiers)
    chaotic = [f"{c} / {k}" for (c, k), cm in measures.items() if not cm.smooth]
    changed = {p: sum(p in cm.changed_by for cm in measures.values()) for p in paths}
    effect = ", ".join(f"{p} {n}" for p, n in changed.items())
    n_by_kind = {k: sum(r.kind == k for r in rows) for k in ("recorded", "outcome", "finite",
                                                               "mean", "median")}
    head = [
        f"# nmpcbench regression baseline of study {s.study!r} ({study_file}).",
        "# Recorded with (re-record with the same command whenever results change on purpose):",
        f"#   {command}",
        "# Check a results folder of the same study and seeds with",
        f"#   nmpcbench run {study_file} --out DIR && nmpcbench check DIR --baseline FILE",
        "#",
        f"# Measurements: the study's seeds {s.seed}..{s.seed + s.runs - 1} (base seed {s.seed}) "
        "on the default evaluation",
        "# path give every value; the same seeds on the paths",
        *(f"#   {p}" for p in paths),
        f"# and the base seeds {seeds} on the default path give the bands.",
        f"# Cells (of {len(measures)}) in which each path changed any run's numbers: {effect}",
        "# (a path that changes nothing computes bit for bit what the default does).",
        "# Paths: interpreted/compiled = NMPCBENCH_EVAL_PATH, cflags=F = NMPCBENCH_CFLAGS (see",
        "# nmpcbench/compute/codegen.py), ulp=K = every initial state moved by K units in the "
        "last place.",
        "#",
        "# Bands (nmpcbench/study/baseline_record.py says the same at length):",
        "# - recorded: exactly the runs the study expects.",
        f"# - smooth cells (on every path every run kept its outcome and moved <= {SMOOTH:g} "
        "relative):",
        f"#   counts exact; statistics within a relative {FLOOR:g} (log scale) of the value.",
        "# - chaotic cells (a changed rounding moves runs):",
        "#   counts (each outcome, finite runs): the tighter of the central "
        f"{1 - ALPHA:.4g} of Binomial(runs, p),",
        "#   p in the 95 % Clopper-Pearson interval of the rate pooled over the recorded and "
        "seed runs, and",
        "#   the recorded count +- the runs that may flip (Binomial(runs, q), q the 95 % bound "
        "of the rate at",
        "#   which the recorded runs changed outcome on the paths); widened to the paths' "
        "counts;",
        "#   statistics: tol = max(floor, t(m) x path_rms, t(b) x kappa x sqrt(2) x seed_sd), "
        "in log scale",
        "#   for positive statistics: path_rms = RMS move over the m paths that changed the "
        "cell, seed_sd =",
        "#   sd over the b+1 base seeds, kappa = RMS move of a run on those paths / (sqrt(2) x "
        "sd of a run",
        f"#   over all seeds); t(k) = Student t quantile {1 - ALPHA / 2:g}, k degrees of "
        "freedom.",
        "#   where a path changed a run's outcome, a mean moves as between seeds (kappa >= 1: "
        "a run may",
        "#   land in another regime, e.g. quench); its median keeps the measured kappa.",
        "# - medians beside means where the mean lies outside [Q1, Q3] in the recorded or a "
        "seed run, or outcomes flip;",
        "#   NaN in every measurement must stay NaN; NaN in only some is not checked.",
        f"# Chaotic cells here: {', '.join(chaotic) or 'none'}.",
        "# Rows: " + ", ".join(f"{k} {n}" for k, n in n_by_kind.items()) + "; each row's "
        "basis says how its band was obtained.",
        *t_head,
        "",
        "format = 2",
        f"study = {toml_value(s.study)}",
        f"runs = {s.runs}",
        f"seed = {s.seed}",
        f"convention = {toml_value(s.convention)}",
        f"paths = {toml_value(list(paths))}",
        f"seeds = {toml_value(list(seeds))}",
        *t_top,
    ]
    body = []
    for r in rows:
        body += ["[[check]]", f"comparison = {toml_value(r.comparison)}",
                 f"controller = {toml_value(r.controller)}", f"kind = {toml_value(r.kind)}",
                 f"quantity = {toml_value(r.quantity)}", f"value = {toml_value(r.value)}",
                 f"lo = {toml_value(r.lo)}", f"hi = {toml_value(r.hi)}",
                 f"basis = {toml_value(r.basis)}", ""]
    return "\n".join(head + body + t_body)


def record(study_file: str | Path, out: str | Path, *, command: str, **kwargs) -> list[Row]:
    """Measure, derive and write the baseline ``out``; return its rows."""
    ms = measure(study_file, **kwargs)
    rows, measures = derive(ms)
    tiers = derive_tiers(ms, log=kwargs.get("log", print))
    text = render(ms, rows, measures, study_file=str(study_file), command=command,
                  tiers=tiers)
    Path(out).write_text(text)
    return rows
