"""Study files (TOML) -> validated, frozen study objects (:func:`read_study`).

Validation reads the tables, builds the plants and validates every parameter; it builds no
controller against a plant: that dry run (:mod:`nmpcbench.study.load`) comes before the runs.

A study names plant variants, controllers, the Monte Carlo runs and the base seed, the metric
convention and, optionally, the paper's values to print beside ours. Swapping a controller or
an estimator is an edit of the study file only. Layout (every key but the required ones
optional)::

    [study]
    name = "quick"                 # default: the file's stem
    description = "..."
    runs = 20                      # Monte Carlo runs per (variant, controller)
    seed = 0                       # run i uses seed + i, for every controller (paired runs)
    convention = "sum"             # or "integral" (see nmpcbench.core.metrics)
    reference = "PID"              # label(s) the paired differences are taken to: a string
                                   # or a list (["CACC", "CACC (robust)"]), one block each
    allowance = 0.75               # success: settling allowance, a fraction of each plateau;
                                   # the band holds from there on (legacy: tail = 1 - allowance)
    preview = 10                   # samples of future reference every controller is shown and
                                   # the success test allows before a switch (default: none
                                   # declared; nmpcbench.core.outcome)
    paper_values = "paper/table5.csv"   # relative to the study file
    imports = ["mypkg.extra"]      # modules imported in every worker (they may register plugins)
    figures = ["trajectories", "rmse_runs", "sensitivity", "compute_time"]
    bootstrap = 2000               # bootstrap resamples of the paired differences
    confidence = 0.95

    [[variant]]                    # one comparison of the table
    label = "CSTR 6.5 min"
    plant = "cstr"                 # required
    case = "6.5min"
    noise = "gaussian"             # or "uniform"
    duration = 6.5                 # plant time unit
    overrides = { sigma_v = 0.5 }  # plant parameters or scenario fields (Plant.OVERRIDABLE)
    band = [0.005]                 # success band per controlled state (default: the plant's)
    allowance = 0.5                # this variant's settling allowance (default: the study's)
    preview = 5                    # this variant's preview in samples (default: the study's)
    criteria = ["cB"]              # the controlled states the criteria and success use (all)
    controllers = ["PID", "NMPC"]  # subset of the study's controllers (default: all)
    controller_params = { NMPC = { estimator = "true" } }   # per-variant parameter overrides
    mismatch = { k0 = { rel_std = 0.1 }, hA = { rel = -0.05 } }   # true plant != model, per
                                   # run (laws: rel_std, std, rel_uniform, uniform, rel,
                                   # offset, value; nmpcbench.core.mismatch)
    disturbances = [               # on the true plant, unseen by the controller
      { kind = "step", on = "input", index = 0, time = 2.0, value = -5.0 },
      { kind = "noise", on = "state", index = 1, std = 0.5, correlation = 0.9 },
    ]                              # kinds step, pulse, ramp, noise (nmpcbench.core.disturbance)
    [variant.paper]                # rows of paper_values for this comparison
    problem = "cstr"
    horizon = 6.5
    rows = { CACC = "CACC", PID = "PID" }   # our label -> the paper's controller name

    [[controller]]
    label = "NMPC+EKF"             # default: the name
    name = "nmpc"                  # required, a registered controller
    estimator = "ekf"              # shorthand for params.estimator
    objective = "economic"         # shorthand for params.objective: a plant's named cost or
                                   # { stage = "-F_V * cB", terminal = "..." } (expressions
                                   # over the plant's signals, nmpcbench.core.objective)
    params = { horizon = 10 }      # passed to the controller's Config (it validates them)
    sweep = { horizon = [5, 10, 20] }   # one-at-a-time sweep: one controller per value
    tune = "default"               # tuned before the runs: the controller's declared space,
                                   # or ranges: { kp = [0.5, 50], horizon = [5, 30] }

    [study.tuning]                 # needed by `tune` (nmpcbench.study.tuning)
    budget = 60                    # closed-loop runs per tuned controller and variant
    seeds = { start = 10000, count = 3 }   # or a list; never the evaluation seeds
    metric = "ISE"                 # mean over the seeds; a diverged run scores penalty (1e9);
                                   # "success+ISE": failed runs first (study.tuning_metric)
    racing = true                  # success+ only (and their default): a candidate stops once
                                   # its failed seeds exceed the best score (study.tuning_race)
    sampler = "tpe"                # or "de", "sobol" (nmpcbench.study.samplers)

The tables' keys and types are the dataclasses of :mod:`nmpcbench.study.schema`, read by the same
validator as every parameter (:func:`nmpcbench.plugins.params.build`). Every error is a
:class:`~nmpcbench.core.errors.ConfigError` naming the file, the key and the fix.
"""

from __future__ import annotations

import csv
import dataclasses
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from nmpcbench.core import mismatch as _mismatch
from nmpcbench.core.disturbance import Disturbance
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import CRITERIA
from nmpcbench.core.mismatch import ParameterLaw
from nmpcbench.core.model import Plant
from nmpcbench.core.outcome import check_windows
from nmpcbench.plugins import registry
from nmpcbench.plugins.params import build, suggest
from nmpcbench.study.schema import (
    FIGURES,
    ControllerTable,
    PaperTable,
    StudyTable,
    VariantTable,
    model_choice,
)
from nmpcbench.study.shipped import resolve_study
from nmpcbench.study.spec import ControllerSpec, PaperRows, Study, Tuning, Variant, slug
from nmpcbench.study.tuning_load import check_untuned, need_tuning, read_tuning, tune_space

__all__ = ["FIGURES", "MAX_RUNS", "MAX_SWEEP_VALUES", "ControllerSpec", "PaperRows", "Study",
           "Variant", "read_study", "read_tables", "slug"]

_TOP_KEYS = ("study", "variant", "controller")
#: runs of a study (cells x runs) above which it is refused unless forced: 100000 runs of the
#: cheapest cell are about an hour on one core and 1 GB of records
MAX_RUNS = 100_000
#: values of a controller's sweep above which it is refused unless forced (every value is a
#: controller, built against every variant at load)
MAX_SWEEP_VALUES = 1_000
#: bytes of a study file above which it is not parsed unless forced (TOML is read in Python:
#: a sweep of a million values takes 30 s to parse); the shipped ones are below 20 kB
MAX_FILE_BYTES = 1_000_000
#: [study] keys that count something: TOML integers only (``runs = 1e9`` is a float)
_COUNTS = ("runs", "seed", "bootstrap")
T = TypeVar("T")


class _File:
    """The study file being read: builds error messages that name it and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def error(self, key: str, problem: str, fix: str) -> ConfigError:
        return ConfigError(f"{self.path}: {key}: {problem}; {fix}")

    def table(self, cls: type[T], raw: Any, where: str) -> T:
        """``raw`` read as the schema dataclass ``cls``."""
        if not isinstance(raw, Mapping):
            raise self.error(where, f"must be a table, got {raw!r}", f"write [{where}] with keys")
        return build(cls, raw, f"{self.path}: {where}", noun="key", sep=".")


#: byte-order marks a study file may start with, and what they say
_BOMS = ((b"\xef\xbb\xbf", "a UTF-8 byte-order mark (BOM)"),
         (b"\xff\xfe", "a UTF-16 byte-order mark (the file is UTF-16)"),
         (b"\xfe\xff", "a UTF-16 byte-order mark (the file is UTF-16)"))


def read_text(path: Path, force: bool = False) -> str:
    """The study file's text: UTF-8 without a byte-order mark, at most
    :data:`MAX_FILE_BYTES` unless ``force``, or a ConfigError naming the file and the
    problem."""
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES and not force:
            raise ConfigError(f"{path}: {size} bytes, more than the cap of {MAX_FILE_BYTES} "
                              "for a study file (a sweep of a million values?); shorten it, "
                              "or pass --force (force=True)")
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the study file ({exc.strerror})") from None
    for bom, what in _BOMS:
        if data.startswith(bom):
            raise ConfigError(f"{path}: starts with {what}; save it as UTF-8 without BOM")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}: not UTF-8 text (byte {data[exc.start]:#04x} at offset "
                          f"{exc.start}, line {line}); save it as UTF-8") from None


def _read(path: Path, force: bool = False) -> dict[str, Any]:
    try:
        raw = tomllib.loads(read_text(path, force))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc}); fix the syntax there") from None
    for key in raw:
        if key not in _TOP_KEYS:
            raise ConfigError(f"{path}: {key}: unknown top-level key{suggest(key, list(_TOP_KEYS))}"
                              "; use [study], [[variant]] and [[controller]]")
    for key, what in (("variant", "[[variant]]"), ("controller", "[[controller]]")):
        if not isinstance(raw.get(key), list) or not raw[key]:
            raise ConfigError(f"{path}: {key}: no {what} tables; add at least one {what}")
    return raw


def _imports(f: _File, modules: tuple[str, ...]) -> None:
    for mod in modules:
        try:
            __import__(mod)
        except ImportError as exc:
            raise f.error("study.imports", f"cannot import {mod!r} ({exc})",
                          "install the module or put it on PYTHONPATH") from None


# ----------------------------------------------------------------------------- controllers
def _expand(f: _File, i: int, c: ControllerTable, force: bool) -> list[ControllerSpec]:
    """One spec per controller table, or one per swept value."""
    where = f"controller[{i}]"
    label = c.label or c.name
    params = dict(c.params)
    if c.estimator is not None:
        if "estimator" in params:
            raise f.error(f"{where}.estimator", "given twice (also in params)", "keep one")
        params["estimator"] = c.estimator
    if c.objective is not None:
        if "objective" in params:
            raise f.error(f"{where}.objective", "given twice (also in params)", "keep one")
        _takes_objective(f, where, c.name)
        params["objective"] = c.objective
    tune = (tune_space(str(f.path), where, c.name, c.tune, params, c.sweep)
            if c.tune is not None else ())
    if not c.sweep:
        return [ControllerSpec(label, c.name, params, base_label=label, tune=tune,
                               model=model_choice(c.model))]
    out = []
    for key, values in c.sweep.items():
        if not isinstance(values, list) or not values:
            raise f.error(f"{where}.sweep.{key}", f"{values!r:.200} is not a list of values",
                          f"write {key} = [v1, v2, ...]")
        if len(values) > MAX_SWEEP_VALUES and not force:
            raise f.error(f"{where}.sweep.{key}", f"{len(values)} values, more than the cap "
                          f"of {MAX_SWEEP_VALUES} (each is a controller built at load)",
                          "sweep fewer values, or pass --force (force=True)")
        out += [ControllerSpec(f"{label} {key}={v}", c.name, {**params, key: v}, sweep_key=key,
                               sweep_value=v, base_label=label, tune=tune,
                               model=model_choice(c.model)) for v in values]
    return out


def _has_objective(name: str) -> bool | None:
    """Whether controller ``name``'s Config has an ``objective`` option (None: no dataclass
    Config to tell)."""
    config = getattr(registry.controller_class(name), "Config", None)
    if not dataclasses.is_dataclass(config):
        return None
    return "objective" in {fld.name for fld in dataclasses.fields(config)}


def _takes_objective(f: _File, where: str, name: str) -> None:
    """A controller given ``objective`` has that option (one line otherwise)."""
    if name not in registry.names("controller") or _has_objective(name) is not False:
        return  # an unknown name is reported as such; a Config of another kind validates
    takes = [n for n in registry.names("controller") if _has_objective(n)]
    raise f.error(f"{where}.objective", f"controller {name!r} has a fixed cost and takes no "
                  "objective", f"use one of {takes}, or drop the key")


def _controllers(f: _File, tables: list[ControllerTable], force: bool = False
                 ) -> list[ControllerSpec]:
    known = set(registry.names("controller"))
    estimators = set(registry.names("estimator")) | {"auto"}
    specs: list[ControllerSpec] = []
    for i, c in enumerate(tables):
        if c.name not in known:
            raise f.error(f"controller[{i}].name", f"controller {c.name!r} is not registered"
                          f"{suggest(c.name, sorted(known))}",
                          f"use one of {sorted(known)} or install the package that provides it")
        specs += _expand(f, i, c, force)
    labels = [s.label for s in specs]
    slugs = [slug(lab) for lab in labels]
    for lab, sl in zip(labels, slugs, strict=True):
        if labels.count(lab) > 1:
            raise f.error("controller.label", f"label {lab!r} is used twice",
                          "give each [[controller]] its own label")
        if slugs.count(sl) > 1:
            raise f.error("controller.label", f"labels {lab!r} and another one map to the "
                          f"same folder name {sl!r}", "make the labels differ in letters")
    for s in specs:  # the controller's Config validates its parameters
        est = s.params.get("estimator")
        if isinstance(est, str) and est not in estimators:
            raise f.error(f"controller {s.label!r}.estimator", f"unknown estimator {est!r}"
                          f"{suggest(est, sorted(estimators))}",
                          f"use one of {sorted(estimators)}")
        registry.create_controller(s.name, s.params,
                                   where=f"{f.path}: controller {s.label!r} ({s.name})")
    return specs


# ----------------------------------------------------------------------------- variants
def _paper_rows(f: _File, where: str, raw: Any, csv_path: Path | None,
                labels: set[str]) -> PaperRows:
    spec = f.table(PaperTable, raw, where)
    if csv_path is None:
        raise f.error(where, "paper rows need a paper_values file",
                      'add paper_values = "path/to/table.csv" to [study]')
    table = _read_paper_csv(f, csv_path)
    rows = {r["controller"]: {c: float(r[c]) for c in CRITERIA if r.get(c) not in (None, "")}
            for r in table if r.get("problem") == spec.problem
            and abs(float(r.get("horizon", "nan")) - spec.horizon) < 1e-9}
    if not rows:
        have = sorted({(r.get("problem"), r.get("horizon")) for r in table})
        raise f.error(where, f"{csv_path.name} has no rows for problem {spec.problem!r}, "
                      f"horizon {spec.horizon:g}", f"choose one of {have}")
    ours = {}
    for label, name in spec.rows.items():
        if label not in labels:
            raise f.error(f"{where}.rows.{label}", f"no controller labelled {label!r}"
                          f"{suggest(label, sorted(labels))}", f"use one of {sorted(labels)}")
        if name not in rows:
            raise f.error(f"{where}.rows.{label}", f"{csv_path.name} has no controller "
                          f"{name!r} for this comparison", f"use one of {sorted(rows)}")
        ours[label] = name
    return PaperRows(source=str(csv_path), rows=rows, ours=ours)


def _read_paper_csv(f: _File, path: Path) -> list[dict[str, str]]:
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()
                 and not ln.lstrip().startswith("#")]
    except OSError as exc:
        raise f.error("study.paper_values", f"cannot read {path} ({exc.strerror})",
                      "give a path relative to the study file") from None
    rows = list(csv.DictReader(lines))
    need = {"problem", "horizon", "controller"}
    if not rows or not need <= set(rows[0]):
        raise f.error("study.paper_values", f"{path} needs the columns {sorted(need)} and "
                      f"some of {list(CRITERIA)}", "fix the CSV header")
    return rows


def _chosen(f: _File, where: str, v: VariantTable, specs: list[ControllerSpec]
            ) -> tuple[str, ...]:
    """The labels of the controllers run on a variant (a base label selects its sweep)."""
    base_labels = {c.base_label for c in specs}
    labels = {c.label for c in specs}
    chosen: list[str] = []
    for name in v.controllers if v.controllers is not None else [c.base_label for c in specs]:
        if name not in base_labels and name not in labels:
            raise f.error(f"{where}.controllers", f"no controller labelled {name!r}"
                          f"{suggest(str(name), sorted(base_labels))}",
                          f"use labels of [[controller]]: {sorted(base_labels)}")
        chosen += [c.label for c in specs if name in (c.label, c.base_label)]
    return tuple(dict.fromkeys(chosen))


def _scenario(f: _File, where: str, label: str, v: VariantTable, plant: Plant,
              overrides: dict[str, Any], seed: int
              ) -> tuple[dict[str, dict[str, Any]], tuple[dict[str, Any], ...]]:
    """The variant's mismatch laws and disturbances, checked against its plant, in JSON form.

    The true plant of the first seed is built here, so a law the plant refuses fails at load.
    """
    laws: dict[str, ParameterLaw] = {}
    for name, raw in v.mismatch.items():
        laws[name] = f.table(ParameterLaw, raw, f"{where}.mismatch.{name}")
    try:
        _mismatch.check(laws, plant.params, repr(v.plant))
    except ConfigError as exc:
        raise ConfigError(f"{f.path}: {where}.mismatch.{exc}") from None
    disturbances = []
    for j, raw in enumerate(v.disturbances):
        at = f"{where}.disturbances[{j}]"
        d = f.table(Disturbance, raw, at)
        try:
            d.check(plant, plant.duration)
        except ConfigError as exc:
            raise ConfigError(f"{f.path}: {at}.{exc}") from None
        disturbances.append(d.describe())
    if laws:
        drawn = _mismatch.draw(laws, plant.params, seed)
        try:
            registry.create_plant(v.plant, v.case, v.noise, **{**overrides, **drawn})
        except ConfigError as exc:
            raise ConfigError(f"{f.path}: {where} ({label!r}): the true plant of seed {seed} "
                              f"({drawn}) cannot be built: {exc}") from None
    return {k: law.describe() for k, law in laws.items()}, tuple(disturbances)


def _success(f: _File, where: str, v: VariantTable, s: StudyTable,
             overrides: dict[str, Any]) -> float:
    """The variant's preview (into the plant's ``overrides``) and its tail (1 - allowance)."""
    preview = v.preview if v.preview is not None else s.preview
    if preview is not None:
        if "preview" in overrides:
            raise f.error(f"{where}.preview", "given both as a key and in overrides",
                          "keep one")
        overrides["preview"] = preview
    return 1.0 - (v.allowance if v.allowance is not None else s.settling_allowance)


def _variant(f: _File, i: int, v: VariantTable, specs: list[ControllerSpec],
             paper_csv: Path | None, s: StudyTable) -> Variant:
    where = f"variant[{i}]"
    label = v.label or f"{v.plant} {v.case or ''}".strip()
    overrides = dict(v.overrides)
    if v.duration is not None:
        overrides["duration"] = v.duration
    if v.criteria is not None:
        if "criteria" in overrides:
            raise f.error(f"{where}.criteria", "given both as a key and in overrides",
                          "keep one")
        overrides["criteria"] = tuple(v.criteria)
    tail = _success(f, where, v, s, overrides)
    try:
        plant = registry.create_plant(v.plant, v.case, v.noise, **overrides)
    except ConfigError as exc:
        raise ConfigError(f"{f.path}: {where} ({label!r}): {exc}") from None
    band = v.band_tuple
    n_c = len(plant.reference.indices)
    if band is not None and len(band) not in (1, n_c):
        raise f.error(f"{where}.band", f"{list(band)}", "give one positive value or one per "
                      f"controlled state ({n_c})")
    try:
        check_windows(plant, tail)
    except ConfigError as exc:
        raise ConfigError(f"{f.path}: {where} ({label!r}): {exc}") from None
    chosen = _chosen(f, where, v, specs)
    by_label = {c.label: c for c in specs}
    cparams = {}
    for lab, p in v.controller_params.items():
        if lab not in chosen:
            raise f.error(f"{where}.controller_params.{lab}", "not a controller of this "
                          "variant", f"use one of {list(chosen)}")
        if not isinstance(p, Mapping):
            raise f.error(f"{where}.controller_params.{lab}", f"{p!r} is not a table",
                          "write { key = value }")
        spec = by_label[lab]
        check_untuned(str(f.path), f"{where}.controller_params.{lab}", spec.tune, p)
        registry.create_controller(spec.name, {**spec.params, **p},
                                   where=f"{f.path}: {where}.controller_params.{lab}")
        cparams[lab] = dict(p)
    paper = (_paper_rows(f, f"{where}.paper", v.paper, paper_csv, set(chosen))
             if v.paper is not None else None)
    mismatch, disturbances = _scenario(f, where, label, v, plant, overrides, s.seed)
    return Variant(label, v.plant, v.case, v.noise, overrides, band, chosen, cparams, paper,
                   mismatch, disturbances, tail)


# ----------------------------------------------------------------------------- the study
def _counts(f: _File, table: Mapping[str, Any]) -> None:
    for key in _COUNTS:
        value = table.get(key)
        if isinstance(value, float) or isinstance(value, bool):
            fix = (f"write an integer, e.g. {key} = {int(value)}"
                   if isinstance(value, float) and value.is_integer() and abs(value) < 1e18
                   else "write an integer")
            raise f.error(f"study.{key}", f"{value!r} is not an integer (a count)", fix)


def read_study(path: str | Path, *, runs: int | None = None, seed: int | None = None,
               force: bool = False) -> Study:
    """Read and validate a study file (a path, or a shipped study's name such as ``"quick"``:
    :func:`~nmpcbench.study.shipped.resolve_study`); ``runs``/``seed`` override its values.

    Plants are built and controller parameters validated here (by the controllers' own
    Config); no controller is built against a plant (that is the dry run,
    :func:`nmpcbench.study.load.load_study`). Studies of more than :data:`MAX_RUNS` runs and
    sweeps of more than :data:`MAX_SWEEP_VALUES` values, and files over
    :data:`MAX_FILE_BYTES`, are refused unless ``force``; counts (``runs``, ``seed``,
    ``bootstrap``) must be integers, a ``paper_values`` file must exist.
    """
    path = resolve_study(path)
    return _from_tables(_read(path, force), path, runs=runs, seed=seed, force=force)


def read_tables(study: Mapping[str, Any], variants: Sequence[Mapping[str, Any]],
                controllers: Sequence[Mapping[str, Any]], *, base: str | Path = ".",
                force: bool = False) -> Study:
    """A study built in Python, validated exactly as a study file is by :func:`read_study`.

    Args:
        study: the ``[study]`` table (``name`` is required here: there is no file stem).
        variants: the ``[[variant]]`` tables; ``controllers``: the ``[[controller]]`` tables.
        base: the folder relative paths (``paper_values``) resolve against.
        force: as in :func:`read_study`.
    """
    if not isinstance(study, Mapping) or not study.get("name"):
        raise ConfigError("study: give the study a name, e.g. {'name': 'mine', 'runs': 10}")
    raw = {"study": dict(study), "variant": list(variants), "controller": list(controllers)}
    for key, what in (("variant", "variants"), ("controller", "controllers")):
        if not raw[key]:
            raise ConfigError(f"study {study['name']!r}: no {what}; give at least one")
    where = Path(base) / f"<study {study['name']!r} built in Python>"
    return _from_tables(raw, where, force=force)


def _study_table(f: _File, raw: Any, overrides: Mapping[str, int]
                 ) -> tuple[StudyTable, Tuning | None]:
    """``[study]`` (with the ``runs``/``seed`` ``overrides``) and its ``[study.tuning]``."""
    tuning_raw = None
    if isinstance(raw, Mapping):
        raw = dict(raw)
        tuning_raw = raw.pop("tuning", None)
        raw = {**raw, **overrides}
    _counts(f, raw)
    s = f.table(StudyTable, raw, "study")
    tuning = (read_tuning(str(f.path), tuning_raw, s.seed, s.runs) if tuning_raw is not None
              else None)
    return s, tuning


def _paper_csv(f: _File, s: StudyTable) -> Path | None:
    """The paper's values file (relative to the study file), checked to exist."""
    if s.paper_values is None:
        return None
    paper_csv = f.path.parent / s.paper_values
    if not paper_csv.is_file():
        raise f.error("study.paper_values", f"cannot read {paper_csv} (it does not exist)",
                      "give the path of the paper's CSV relative to the study file, or remove "
                      "the key")
    return paper_csv


def _variants(f: _File, tables: Sequence[Any], specs: list[ControllerSpec],
              paper_csv: Path | None, s: StudyTable) -> list[Variant]:
    """Every ``[[variant]]``, validated, with labels that differ (also as folder names)."""
    variants = [_variant(f, i, f.table(VariantTable, v, f"variant[{i}]"), specs, paper_csv, s)
                for i, v in enumerate(tables)]
    vlabels = [v.label for v in variants]
    for lab in vlabels:
        if vlabels.count(lab) > 1 or [slug(x) for x in vlabels].count(slug(lab)) > 1:
            raise f.error("variant.label", f"label {lab!r} is used twice (or maps to the same "
                          "folder name as another)", "give each [[variant]] its own label")
    return variants


def _check_size(f: _File, s: StudyTable, variants: list[Variant], force: bool) -> None:
    total = sum(len(v.controllers) for v in variants) * s.runs
    if total > MAX_RUNS and not force:
        raise f.error("study.runs", f"{s.runs} runs per cell make {total} runs, more than "
                      f"the cap of {MAX_RUNS}", "give fewer runs, or pass --force "
                      "(force=True) to run them all")


def _check_references(f: _File, s: StudyTable, labels: list[str]) -> None:
    for ref in s.references:
        if ref not in labels:
            raise f.error("study.reference", f"no controller labelled {ref!r}"
                          f"{suggest(ref, labels)}", f"use one of {labels}")
    if len(set(s.references)) < len(s.references):
        raise f.error("study.reference", f"{list(s.references)} names a label twice",
                      "keep one")


def _from_tables(raw: dict[str, Any], path: Path, *, runs: int | None = None,
                 seed: int | None = None, force: bool = False) -> Study:
    """The validated study of the tables ``raw`` (``path`` names it in errors; its folder is
    where relative paths resolve)."""
    f = _File(path)
    overrides = {k: v for k, v in (("runs", runs), ("seed", seed)) if v is not None}
    s, tuning = _study_table(f, raw.get("study", {}), overrides)
    _imports(f, s.imports)
    specs = _controllers(f, [f.table(ControllerTable, c, f"controller[{i}]")
                             for i, c in enumerate(raw["controller"])], force)
    if tuning is None and any(c.tune for c in specs):
        raise need_tuning(str(path), [c.label for c in specs if c.tune])
    variants = _variants(f, raw["variant"], specs, _paper_csv(f, s), s)
    _check_size(f, s, variants, force)
    _check_references(f, s, [c.label for c in specs])
    return Study(
        name=s.name or path.stem, path=str(path), description=s.description, runs=s.runs,
        seed=s.seed, convention=s.convention, reference=s.references,
        tail=1.0 - s.settling_allowance,
        imports=s.imports, figures=s.figures, bootstrap=s.bootstrap, confidence=s.confidence,
        variants=tuple(variants), controllers=tuple(specs), tuning=tuning,
    )
