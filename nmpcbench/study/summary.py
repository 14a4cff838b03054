"""The study summary: typed, frozen dataclasses built from the run records, and their JSON.

Structure: :class:`Summary` (the study) -> :class:`Comparison` (one plant variant) ->
:class:`Cell` (one controller on it: counts, outcomes and a :class:`~.statistics.Stat` of every
quantity), :class:`PairedBlock` (per reference controller: the paired
:class:`~.statistics.Difference` of every other controller) and :class:`PaperRow` (the paper's
values). ``DIR/summary.json`` is :meth:`Summary.to_json`; tables, figures and the regression
check all read this one object, so they cannot disagree.

What enters the statistics: only runs that ended (status ``ok``) and were neither ``diverged``
nor ``error``; every quantity of the others is left out, whatever their record holds (a run
that left the box at its last sample has finite numbers in old records). A cell states its
``expected`` runs (the study's), the ``recorded`` ones found and the ``finite`` ones (all four
criteria finite), and counts every outcome; each statistic carries its own ``n``.

Per cell: ISE, IAE, ITSE, ITAE, the estimation RMSE of every state, the effort (a deviation
from the steady-state input), the absolute effort, the smoothness and the step-response
quantities per run (maximum settling time, overshoot and rise time over the run's set-point
steps, :mod:`nmpcbench.core.steps`) as :class:`~.statistics.Stat`, and the counted runs with at
least one unsettled step (``unsettled``; their settling time is NaN); where the plant has
constraints, the :class:`Violation` statistics of each and of all together (steps in violation,
maximum, integral: :mod:`nmpcbench.core.constraints`); the compute time per
control step pooled over every step of every run (median and 95th percentile, ms); the mean wall
time per run (s); the controllers' per-step ``Step.info`` values counted over all steps.

Paired differences: for each of the study's references present in a comparison, ``controller -
reference`` of each criterion over the seeds where both runs count (:mod:`.statistics`). The
bootstrap generator is seeded from the study seed and the labels of comparison, reference,
controller and criterion: the summary is deterministic and does not change when a controller is
added elsewhere in the study.
"""

from __future__ import annotations

import hashlib
import json
import math
import types
import typing
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import (
    ALL_CONSTRAINTS,
    CRITERIA,
    STEP_QUANTITIES,
    VIOLATION_STATS,
    parse_violation,
    violation_name,
)
from nmpcbench.core.plant_info import PlantInfo
from nmpcbench.study.config import Study
from nmpcbench.study.plants import variant_plant
from nmpcbench.study.spec import Tuning, Variant
from nmpcbench.study.statistics import MIN_PAIRS, Difference, Stat, describe, paired_difference

FORMAT = 2
FAILED = ("diverged", "error")  # outcomes whose numbers never enter a statistic


@dataclass(frozen=True)
class Sweep:
    """A controller of a one-at-a-time sweep: its base label, the swept key and value."""

    base: str
    key: str
    value: Any


@dataclass(frozen=True)
class Violation:
    """Violation statistics of one constraint (or of all: ``key = "all"``) over a cell's
    counted runs: samples in violation, maximum and integral (units: ``unit``; the totals
    relative to each constraint's scale, :mod:`nmpcbench.core.constraints`)."""

    key: str
    label: str
    kind: str
    unit: str
    steps: Stat
    max: Stat
    integral: Stat


@dataclass(frozen=True)
class Cell:
    """One controller on one comparison (see the module docstring)."""

    controller: str
    name: str
    expected: int
    recorded: int
    finite: int
    outcomes: dict[str, int]
    criteria: dict[str, Stat]
    rmse: dict[str, Stat]
    effort: Stat
    smoothness: Stat
    time_median_ms: float
    time_p95_ms: float
    wall_time_s: float
    info_counts: dict[str, dict[str, int]]
    paper: str | None
    sweep: Sweep | None
    violations: tuple[Violation, ...] = ()  # all constraints first (key "all"), then each
    effort_abs: Stat = field(default_factory=lambda: describe([]))
    settling_time: Stat = field(default_factory=lambda: describe([]))
    overshoot_pct: Stat = field(default_factory=lambda: describe([]))
    rise_time: Stat = field(default_factory=lambda: describe([]))
    stepped: int = 0  # counted runs with at least one set-point step
    unsettled: int = 0  # counted runs with a step that never settled (NaN settling time)
    tuned: dict[str, Any] = field(default_factory=dict)  # tuned parameters (tuned studies)
    tuned_value: float | None = None  # their mean tuning criterion on the tuning seeds
    tuned_candidates: int | None = None  # candidates the tuning tried
    tuned_pruned_runs: int | None = None  # runs racing did not make (0 without racing)
    #: what the controller resolved its automatic settings to, as its runs recorded them
    #: (:func:`resolved_settings`): e.g. ``{"feedback": "lqr", "horizon": 22}``
    resolved: dict[str, Any] = field(default_factory=dict)

    @property
    def success_rate(self) -> float:
        """Share of the recorded runs classified ``success`` (NaN without runs)."""
        return self.outcomes.get("success", 0) / self.recorded if self.recorded else math.nan

    def stat(self, quantity: str) -> Stat:
        """The statistic of ``quantity``: a criterion, ``rmse_<state>``, effort, smoothness."""
        if quantity in self.criteria:
            return self.criteria[quantity]
        if quantity.startswith("rmse_") and quantity[5:] in self.rmse:
            return self.rmse[quantity[5:]]
        if quantity in STEP_QUANTITIES or quantity in ("effort", "effort_abs", "smoothness"):
            return getattr(self, quantity)
        parsed = parse_violation(quantity)
        if parsed is not None:
            for v in self.violations:
                if v.key == parsed[0]:
                    return getattr(v, parsed[1])
        raise KeyError(quantity)


@dataclass(frozen=True)
class PairedRow:
    """One controller's paired differences to a reference, per criterion."""

    controller: str
    differences: dict[str, Difference]


@dataclass(frozen=True)
class PairedBlock:
    """Paired differences of every other controller of a comparison to ``reference``."""

    reference: str
    rows: tuple[PairedRow, ...]


@dataclass(frozen=True)
class PaperRow:
    """The paper's values of one of its controllers; ``ours``: the cell mapped to it."""

    name: str
    values: dict[str, float]
    ours: str | None


@dataclass(frozen=True)
class Comparison:
    """One plant variant: its units, cells, paired blocks and the paper's rows."""

    label: str
    plant: str
    case: str | None
    noise: str
    report_unit: str
    time_unit: str
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_units: tuple[str, ...]
    unmeasured: tuple[int, ...]
    cells: tuple[Cell, ...]
    paired: tuple[PairedBlock, ...]
    paper: tuple[PaperRow, ...]
    paper_source: str | None
    allowance: float = 0.75  # success: settling allowance, fraction of each plateau
    preview: int | None = None  # samples of future reference shown (None: not declared)
    dt: float = math.nan  # sampling time, time_unit

    def cell(self, controller: str) -> Cell:
        return next(c for c in self.cells if c.controller == controller)

    @property
    def constraints(self) -> tuple[Violation, ...]:
        """The violation statistics' descriptions of the first cell that has them (empty
        where the plant has no constraints)."""
        return next((c.violations for c in self.cells if c.violations), ())

    @property
    def estimated(self) -> tuple[str, ...]:
        """Names of the states no output measures (their RMSE is the estimator's work)."""
        return tuple(self.state_names[i] for i in self.unmeasured)


@dataclass(frozen=True)
class Summary:
    """A study's summary (see the module docstring); ``runs``: expected runs per cell."""

    format: int
    study: str
    description: str
    runs: int
    seed: int
    convention: str
    references: tuple[str, ...]
    tail: float
    confidence: float
    bootstrap: int
    min_pairs: int
    comparisons: tuple[Comparison, ...]
    tuning: Tuning | None = None  # [study.tuning] of a tuned study (the cells' ``tuned``)

    def comparison(self, label: str) -> Comparison:
        return next(c for c in self.comparisons if c.label == label)

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly nested dicts; NaN as null. ``from_json(to_json())`` is exact."""
        return _encode(self)

    @staticmethod
    def from_json(data: dict[str, Any]) -> Summary:
        if data.get("format") != FORMAT:
            raise ConfigError(f"summary format {data.get('format')!r} is not {FORMAT}; "
                              "recompute it with `nmpcbench table DIR`")
        return _decode(Summary, data)


# ----------------------------------------------------------------------------- building
def enters_statistics(record: dict[str, Any]) -> bool:
    """Whether a run's numbers enter the statistics (it ended, neither diverged nor error)."""
    return record.get("status") == "ok" and record.get("outcome") not in FAILED


def value(record: dict[str, Any], key: str) -> float:
    """Metric ``key`` of a run, NaN if missing or if the run does not count."""
    v = record.get("metrics", {}).get(key) if enters_statistics(record) else None
    return math.nan if v is None else float(v)


def _step_times(recs: list[dict]) -> dict[str, Any]:
    """Median and 95th percentile of every step's computation time of the cell (ms)."""
    steps = np.concatenate([np.asarray(r.get("step_time_ms", []), float) for r in recs]
                           or [np.zeros(0)])
    if not steps.size:
        return {"time_median_ms": math.nan, "time_p95_ms": math.nan}
    return {"time_median_ms": float(np.median(steps)),
            "time_p95_ms": float(np.percentile(steps, 95))}


def _criteria(recs: list[dict]) -> dict[str, Any]:
    """The criteria's statistics and how many runs have all four finite."""
    crit = np.asarray([[value(r, k) for k in CRITERIA] for r in recs], float).reshape(-1, 4)
    return {"finite": int(np.sum(np.all(np.isfinite(crit), axis=1))),
            "criteria": {k: describe(crit[:, i]) for i, k in enumerate(CRITERIA)}}


def _quantities(recs: list[dict], names: Sequence[str]) -> dict[str, Any]:
    """The statistics of every per-run quantity beside the criteria (RMSE per state, effort,
    the step-response quantities, smoothness) and the runs with steps and unsettled steps."""
    def stats(key: str) -> Stat:
        return describe([value(r, key) for r in recs])

    return {"rmse": {nm: stats(f"rmse_{nm}") for nm in names},
            "effort": stats("effort"), "effort_abs": stats("effort_abs"),
            **{q: stats(q) for q in STEP_QUANTITIES},
            "stepped": sum(value(r, "steps") > 0 for r in recs),
            "unsettled": sum(value(r, "unsettled_steps") > 0 for r in recs),
            "smoothness": stats("smoothness")}


def _tuning_of(study: Study, variant: str, label: str) -> dict[str, Any]:
    """The tuned parameters of the cell and their score (none for an untuned cell)."""
    tuned = next((t for t in study.tuned if (t.variant, t.controller) == (variant, label)),
                 None)
    if tuned is None:
        return {"tuned": {}, "tuned_value": None}
    return {"tuned": dict(tuned.params), "tuned_value": tuned.value,
            "tuned_candidates": tuned.candidates, "tuned_pruned_runs": tuned.pruned_runs}


def _cell(study: Study, label: str, recs: list[dict], names: Sequence[str],
          paper: str | None, variant: str = "") -> Cell:
    wall = [float(r["wall_time_s"]) for r in recs if r.get("wall_time_s") is not None]
    c = study.controller(label)
    return Cell(
        controller=label, name=c.name, expected=study.runs, recorded=len(recs),
        outcomes=dict(sorted(Counter(r["outcome"] for r in recs).items())),
        **_criteria(recs), **_quantities(recs, names), **_step_times(recs),
        wall_time_s=float(np.mean(wall)) if wall else math.nan,
        info_counts=_sum_counts(r.get("info_counts", {}) for r in recs),
        paper=paper,
        sweep=Sweep(c.base_label, c.sweep_key, c.sweep_value) if c.sweep_key else None,
        violations=_violations(recs),
        **_tuning_of(study, variant, label),
        resolved=resolved_settings(recs),
    )


#: ``*_used`` keys left out of :func:`resolved_settings`: how the numbers are computed
#: (interpreted or compiled CasADi), not what the controller does
NOT_AN_ALGORITHM = ("eval_path",)


def resolved_settings(recs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The automatic settings the cell's controller resolved, as its records' controller
    configuration reports them (``meta.controller_config``): every key ``K`` set to
    ``"auto"`` or left None whose resolved value ``K_used`` is a scalar, the same in every
    record (``"varies"`` where the records differ); empty for records without it. So a table
    names what ran where a label does not (MPPI on an LQR law, the horizon derived from the
    plant, the estimator chosen)."""
    seen: dict[str, set[Any]] = {}
    for rec in recs:
        config = rec.get("meta", {}).get("controller_config") or {}
        for key, used in config.items():
            base = key[:-len("_used")]
            if (not key.endswith("_used") or base in NOT_AN_ALGORITHM
                    or config.get(base, "auto") not in ("auto", None)
                    or not isinstance(used, str | int | float | bool)):
                continue
            seen.setdefault(base, set()).add(used)
    return {k: next(iter(v)) if len(v) == 1 else "varies" for k, v in sorted(seen.items())}


def _violations(recs: list[dict]) -> tuple[Violation, ...]:
    """The cell's :class:`Violation` statistics (all constraints, then each), from the
    constraints its records describe."""
    cons = next((c for c in map(_constraints_of, recs) if c), None)
    if not cons:
        return ()

    def stats(key: str, label: str, kind: str, unit: str) -> Violation:
        return Violation(key, label, kind, unit,
                         *(describe([value(r, violation_name(key, q)) for r in recs])
                           for q in VIOLATION_STATS))

    out = [stats(ALL_CONSTRAINTS, "all constraints", "", "relative")]
    out += [stats(c["key"], c["label"], c["kind"], c.get("unit", "")) for c in cons]
    return tuple(out)


def _constraints_of(record: dict) -> list[dict]:
    """The constraint descriptions of a record's plant (records before the typed plant
    description kept them in ``meta.plant``)."""
    plant = record.get("plant") or record.get("meta", {}).get("plant", {})
    return list(plant.get("constraints") or [])


def _rng(study: Study, *labels: str) -> np.random.Generator:
    words = [int.from_bytes(hashlib.sha256(s.encode()).digest()[:4], "little") for s in labels]
    return np.random.default_rng([study.seed, *words])


def _paired(study: Study, comp: str, cells: dict[str, list[dict]],
            min_pairs: int) -> tuple[PairedBlock, ...]:
    blocks = []
    for ref in study.reference:
        if ref not in cells:
            continue
        ref_by_seed = {r["seed"]: r for r in cells[ref]}
        rows = []
        for lab, recs in cells.items():
            if lab == ref:
                continue
            pairs = sorted((r["seed"], r) for r in recs if r["seed"] in ref_by_seed)
            diffs = {k: paired_difference(
                [value(r, k) for _, r in pairs], [value(ref_by_seed[s], k) for s, _ in pairs],
                _rng(study, comp, ref, lab, k), resamples=study.bootstrap,
                confidence=study.confidence, min_pairs=min_pairs) for k in CRITERIA}
            rows.append(PairedRow(lab, diffs))
        blocks.append(PairedBlock(ref, tuple(rows)))
    return tuple(blocks)


def _plant_facts(v: Variant, sample: dict[str, Any]) -> dict[str, Any]:
    """The comparison's plant facts (names, units, unmeasured states, sampling time) from its
    records' plant description (no plugin needed). Records written before they carried one
    (or none yet): the names from their own keys, the input units and the sampling time from
    the variant's plant built from the registry (none and NaN if it cannot be built: a summary
    must not fail for want of a unit)."""
    if sample.get("plant") is not None:
        info = PlantInfo.from_json(sample["plant"])
        return dict(report_unit=info.report_unit, time_unit=info.time_unit,
                    state_names=info.state_names, state_units=info.state_units,
                    input_units=info.input_units, unmeasured=info.unmeasured, dt=info.dt)
    try:
        plant = variant_plant(v)
        units, dt = plant.info.input_units, float(plant.dt)
    except Exception:
        units, dt = (), math.nan
    return dict(report_unit=sample.get("report_unit", ""),
                time_unit=sample.get("time_unit", ""),
                state_names=tuple(sample.get("state_names", [])),
                state_units=tuple(sample.get("state_units", [])), input_units=units,
                unmeasured=tuple(sample.get("unmeasured", [])), dt=dt)


def summarize(study: Study, records: Sequence[dict[str, Any]], *,
              min_pairs: int = MIN_PAIRS) -> Summary:
    """The :class:`Summary` of ``records`` (see the module docstring)."""
    by_cell: dict[tuple[str, str], list[dict]] = {}
    for rec in records:
        by_cell.setdefault((rec["variant"], rec["controller"]), []).append(rec)
    comparisons = []
    for v in study.variants:
        cells = {lab: sorted(by_cell.get((v.label, lab), []), key=lambda r: r["seed"])
                 for lab in v.controllers}
        sample = next((r for rs in cells.values() for r in rs), {})
        facts = _plant_facts(v, sample)
        names = facts["state_names"]
        ours = dict(v.paper.ours) if v.paper else {}
        by_paper = {name: lab for lab, name in ours.items()}
        comparisons.append(Comparison(
            label=v.label, plant=v.plant, case=v.case, noise=v.noise, **facts,
            cells=tuple(_cell(study, lab, recs, names, ours.get(lab), v.label)
                        for lab, recs in cells.items()),
            paired=_paired(study, v.label, cells, min_pairs),
            paper=tuple(PaperRow(nm, dict(vals), by_paper.get(nm))
                        for nm, vals in v.paper.rows.items()) if v.paper else (),
            paper_source=v.paper.source if v.paper else None,
            allowance=v.allowance, preview=v.preview,
        ))
    return Summary(
        format=FORMAT, study=study.name, description=study.description, runs=study.runs,
        seed=study.seed, convention=study.convention, references=tuple(study.reference),
        tail=study.tail, confidence=study.confidence, bootstrap=study.bootstrap,
        min_pairs=min_pairs, comparisons=tuple(comparisons), tuning=study.tuning)


def _sum_counts(dicts: Iterable[dict]) -> dict[str, dict[str, int]]:
    """Per-step info counts (solver status, fallbacks, ...) summed over runs."""
    total: dict[str, Counter] = {}
    for d in dicts:
        for key, c in d.items():
            total.setdefault(key, Counter()).update(c)
    return {k: dict(c.most_common()) for k, c in sorted(total.items())}


# ----------------------------------------------------------------------------- files
def summarize_dir(out: str | Path) -> tuple[Study, list[dict[str, Any]], Summary]:
    """The study, records and summary of a results folder."""
    from nmpcbench.study.runner import load_records, load_study_dir

    study = load_study_dir(out)
    records = load_records(out, study)
    if not records:
        raise ConfigError(f"{out}: no run records of study {study.name!r} here; run it with "
                          "`nmpcbench run STUDY.toml --out DIR` first")
    return study, records, summarize(study, records)


def write_summary(out: str | Path, summary: Summary) -> Path:
    """``DIR/summary.json`` (NaN written as null)."""
    path = Path(out) / "summary.json"
    path.write_text(json.dumps(summary.to_json(), indent=1))
    return path


def read_summary(path: str | Path) -> Summary:
    """A summary written by :func:`write_summary` (a file or a results folder)."""
    path = Path(path)
    path = path / "summary.json" if path.is_dir() else path
    try:
        return Summary.from_json(json.loads(path.read_text()))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read the summary ({exc}); recompute it with "
                          "`nmpcbench table DIR`") from None


# ----------------------------------------------------------------------------- JSON codec
def _encode(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _encode(getattr(obj, f.name)) for f in fields(obj)}
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _encode(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_encode(v) for v in obj]
    if isinstance(obj, np.generic):
        return _encode(obj.item())
    return obj


def _decode(tp: Any, data: Any) -> Any:
    """``data`` (from :func:`_encode`) as type ``tp`` (dataclasses, tuples, dicts, scalars)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is float:
        return math.nan if data is None else float(data)
    if tp is Any or tp in (int, str, bool):
        return data
    if origin in (typing.Union, types.UnionType):
        if data is None and type(None) in args:
            return None
        return _decode(next(a for a in args if a is not type(None)), data)
    if origin is tuple:
        return tuple(_decode(args[0], d) for d in data)
    if origin is dict:
        return {k: _decode(args[1], d) for k, d in data.items()}
    if isinstance(tp, type) and is_dataclass(tp):
        hints = typing.get_type_hints(tp)  # fields with a default may be missing (older files)
        return tp(**{f.name: _decode(hints[f.name], data[f.name]) for f in fields(tp)
                     if f.name in data or (f.default is MISSING
                                           and f.default_factory is MISSING)})
    raise TypeError(f"cannot decode {tp!r}")
