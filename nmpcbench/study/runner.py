"""Expand a study into independent runs and execute them: serially, in local processes, or on
a Dask cluster. Every finished run's record is written at once (:mod:`.records`), so an
interrupted study resumes where it stopped.

Runs: variant x controller x seed, with run i of every controller on every variant using seed
``study.seed + i``. The plant's noise comes from the seed alone (common random numbers, see
:mod:`nmpcbench.core.simulate`), so run i of two controllers is a paired comparison.

Determinism: a run depends only on its :class:`RunSpec`; the executor changes where it runs, not
what it computes, so serial, process and Dask execution give the same numbers on one machine
(bit for bit on one CasADi evaluation path). A run that diverges keeps its record (status
``diverged``); a run whose controller raised (a solver exception, a bug) is recorded with status
``error`` and its traceback; both are counted in the tables. A :class:`ConfigError` raised in a
run (a bad parameter only the controller's ``build`` can see) stops the study: it would fail
every run alike.

Build once, run many: each worker keeps the built closed loops
(:class:`nmpcbench.core.simulate.ClosedLoop`: the controller built for the plant variant) per
cell -- plant, controller name and parameters -- and only resets them per seed. The cache is
per process and per thread (Dask workers may run several threads; a built controller holds
buffers and is not shared between threads), bounded to the :data:`LOOP_CACHE_SIZE` cells used
last (a serial study, which runs in the calling process, clears it when it ends). A reset
re-initializes everything a run mutates, so a run of a reused loop is bit-identical
to one built afresh (``tests/test_reuse.py``). A build that fails with an error other than a
:class:`ConfigError` is not cached: every run of the cell is recorded as ``error``.

Model mismatch and disturbances (a variant's ``mismatch`` and ``disturbances``, the run's
``scenario``): the cell's loop is the nominal variant's (the controller is built for the nominal
plant and shared with the variant without them); per run the true parameters are drawn from the
seed (:mod:`nmpcbench.core.mismatch`), the true plant is built with them (kept while they do
not change: fixed offsets build it once) and the loop runs against it with the disturbances
(:meth:`nmpcbench.core.simulate.ClosedLoop.run`). The drawn values are recorded (``mismatch``)
with the run.
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import threading
import time
import traceback
from collections import Counter, OrderedDict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import cache
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.model import Plant
from nmpcbench.core.outcome import classify
from nmpcbench.core.simulate import ClosedLoop, prediction_model
from nmpcbench.core.steady import SteadyInputs
from nmpcbench.plugins import registry
from nmpcbench.plugins.registry import UnknownNameError
from nmpcbench.study import folder
from nmpcbench.study.config import Study, Variant
from nmpcbench.study.default_check import saturation
from nmpcbench.study.frozen import FrozenMap
from nmpcbench.study.plants import build_plant, plant_spec
from nmpcbench.study.progress import Progress
from nmpcbench.study.provenance import path_differences, provenance
from nmpcbench.study.records import FORMAT, run_arrays, write_record
from nmpcbench.study.runspec import PlantSpec, RunSpec, ScenarioSpec
from nmpcbench.study.scenario import scenario_of, true_plant_of
from nmpcbench.study.workers import WorkerDied, WorkerPool


def cell_params(study: Study, v: Variant, label: str) -> dict[str, Any]:
    """The parameters of controller ``label`` on variant ``v`` (its own, then the variant's)."""
    return {**study.controller(label).params, **v.controller_params.get(label, {})}


@dataclass(frozen=True)
class _Cell:
    """What the runs of one (variant, controller) share, typed once."""

    variant: str
    controller: str
    plant: PlantSpec
    controller_name: str
    params: FrozenMap
    band: tuple[float, ...] | None
    tail: float
    scenario: ScenarioSpec
    model: FrozenMap


def _cell(study: Study, v: Variant, label: str, extra: dict[str, Any] | None = None) -> _Cell:
    params = {**cell_params(study, v, label), **(extra or {})}
    c = study.controller(label)
    return _Cell(v.label, label, plant_spec(v), c.name, FrozenMap(params), v.band, v.tail,
                 ScenarioSpec.of(v.mismatch, v.disturbances), FrozenMap(c.model))


def _cells(study: Study) -> list[_Cell]:
    return [_cell(study, v, label) for v in study.variants for label in v.controllers]


def _spec(study: Study, cell: _Cell, i: int, seed: int | None = None) -> RunSpec:
    return RunSpec(variant=cell.variant, controller=cell.controller,
                   seed=study.seed + i if seed is None else seed,
                   index=i, plant=cell.plant, controller_name=cell.controller_name,
                   params=cell.params, band=cell.band, tail=cell.tail,
                   convention=study.convention, imports=study.imports, scenario=cell.scenario,
                   model=cell.model)


def cell_run(study: Study, v: Variant, label: str, seed: int, index: int,
             extra: dict[str, Any] | None = None) -> RunSpec:
    """The run of controller ``label`` on variant ``v`` with ``seed``; ``extra`` parameters
    (a tuning candidate) override the cell's."""
    return _spec(study, _cell(study, v, label, extra), index, seed)


def iter_runs(study: Study) -> Iterator[RunSpec]:
    """All runs of ``study``, made one at a time (memory does not grow with ``runs``), ordered
    seed-major (run 0 of every cell first), so that a partial study holds balanced cells and
    the progress bar's estimate is representative."""
    cells = _cells(study)
    for i in range(study.runs):
        for cell in cells:
            yield _spec(study, cell, i)


def count_runs(study: Study) -> int:
    """How many runs :func:`iter_runs` makes (without making them)."""
    return sum(len(v.controllers) for v in study.variants) * study.runs


def expand(study: Study) -> list[RunSpec]:
    """All runs of ``study`` as a list (:func:`iter_runs`; for small studies and tests)."""
    return list(iter_runs(study))


def _run_order(study: Study) -> dict[tuple[str, str], tuple[int, _Cell]]:
    """(variant, controller) -> (position in :func:`iter_runs`'s cycle, its cell)."""
    return {(c.variant, c.controller): (n, c) for n, c in enumerate(_cells(study))}


def plant_of(spec: RunSpec) -> Plant:
    """The run's nominal plant (built once per process)."""
    return build_plant(spec.plant)


@cache
def _steady(plant: PlantSpec) -> SteadyInputs:
    """The model's steady-state input of every set point of a variant's plant, solved once per
    process (for the effort as a deviation, :mod:`nmpcbench.core.metrics`)."""
    return SteadyInputs.of(build_plant(plant))


#: cells whose built closed loops a worker thread keeps (least recently used dropped first).
#: Runs come seed-major (every cell's run 0, then every cell's run 1, ...), so the cache only
#: helps when it holds all cells of a study: the Table 5 study has 76, about 1 MB each.
LOOP_CACHE_SIZE = 256
_local = threading.local()


def closed_loop(spec: RunSpec) -> ClosedLoop:
    """The built closed loop of ``spec``'s cell, from this thread's cache or built now."""
    return _cached_loop(spec)[0]


def _cached_loop(spec: RunSpec) -> tuple[ClosedLoop, float]:
    """The cell's closed loop and the seconds spent building it now (0 if it was cached)."""
    cache: OrderedDict[tuple[Any, ...], ClosedLoop] | None = getattr(_local, "loops", None)
    if cache is None:
        cache = _local.loops = OrderedDict()
    key = (spec.plant, spec.controller_name, spec.params, spec.model)
    loop = cache.get(key)
    if loop is not None:
        cache.move_to_end(key)
        return loop, 0.0
    t0 = time.perf_counter()
    controller = registry.create_controller(spec.controller_name, spec.controller_params())
    plant = plant_of(spec)
    model = prediction_model(plant, spec.model_choice()) if spec.model else None
    loop = ClosedLoop(plant, controller, model=model)
    cache[key] = loop
    while len(cache) > LOOP_CACHE_SIZE:
        cache.popitem(last=False)
    return loop, time.perf_counter() - t0


def clear_loop_cache() -> None:
    """Forget this thread's built closed loops (tests, benchmarks)."""
    _local.loops = OrderedDict()


def _info_counts(infos: Iterable[dict]) -> dict[str, dict[str, int]]:
    """Per info key with str/bool values: how often each value occurred (solver status...)."""
    counts: dict[str, Counter] = {}
    for info in infos:
        for k, val in info.items():
            if isinstance(val, str | bool):
                counts.setdefault(k, Counter())[str(val)] += 1
    return {k: dict(c) for k, c in counts.items()}


def _where(spec: RunSpec) -> str:
    return f"variant {spec.variant!r}, controller {spec.controller!r}, seed {spec.seed}"


def execute(spec: RunSpec) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
    """Run one closed loop; return its record and trajectories (None for an ``error`` run).

    A ConfigError (bad input that only a run could see, a plugin missing in this worker) is
    raised with the run's variant, controller label and seed in its message: it would fail
    every run of the cell alike, so the study stops. ``wall_time_s`` is the record's whole
    cost, ``build_time_s`` the part spent building the closed loop (0 when this worker thread
    had it built already).
    """
    try:
        return _execute(spec)
    except UnknownNameError as exc:
        raise ConfigError(
            f"{_where(spec)}, on {platform.node()}: {exc}; a plugin registered at run time "
            "must be importable in every worker process: list its module in [study] imports"
        ) from None
    except ConfigError as exc:
        raise ConfigError(f"{_where(spec)}: {exc}") from None


def _import_plugins(spec: RunSpec) -> None:
    for mod in spec.imports:
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            raise ConfigError(
                f"cannot import {mod!r} from [study] imports on {platform.node()} ({exc}); "
                "install it (or put it on PYTHONPATH) on every worker") from None


def _base_record(spec: RunSpec, plant: Plant | None) -> dict[str, Any]:
    record: dict[str, Any] = {
        "format": FORMAT, "key": spec.key, "spec_hash": spec.hash, "variant": spec.variant,
        "controller": spec.controller, "controller_name": spec.controller_name,
        "params": spec.controller_params(), "seed": spec.seed, "index": spec.index,
        "provenance": provenance(spec.imports),
    }
    if plant is not None:  # the plant's typed description (a folder reads without plugins)
        record["plant"] = plant.info.to_json()
    return record


def error_record(spec: RunSpec, message: str, tb: str = "", wall_time_s: float = 0.0
                 ) -> dict[str, Any]:
    """The record of a run that produced no trajectory (its controller or worker failed)."""
    plant = plant_of(spec)
    return {**_base_record(spec, plant), "status": "error", "outcome": "error", "metrics": {},
            "info_counts": {}, "message": message, "traceback": tb,
            "wall_time_s": wall_time_s, "meta": {}}


def _execute(spec: RunSpec) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
    _import_plugins(spec)
    plant = plant_of(spec)
    record = _base_record(spec, plant)
    t0 = time.perf_counter()
    loop: ClosedLoop | None = None
    build_s = 0.0
    drawn: dict[str, float] = {}
    try:
        true_plant, drawn = true_plant_of(spec, plant)
    except ConfigError as exc:  # this seed's draw gave a plant its module refuses: a result
        return {**error_record(spec, f"the true plant drawn for this seed was refused: {exc}",
                               "", time.perf_counter() - t0), "build_time_s": 0.0}, None
    if drawn:
        record["mismatch"] = drawn
    try:
        loop, build_s = _cached_loop(spec)
        run = loop.run(spec.seed, true_plant=true_plant,
                       disturbances=scenario_of(spec).disturbances)
    except ConfigError:
        raise
    except Exception as exc:  # a controller or solver crash is a result, not an abort
        if loop is None:  # the build failed
            build_s = time.perf_counter() - t0
        return {**error_record(spec, f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                               time.perf_counter() - t0), "build_time_s": build_s,
                **({"mismatch": drawn} if drawn else {})}, None
    wall = time.perf_counter() - t0
    step_ms = run.step_time[np.isfinite(run.step_time)] * 1e3
    record.update(
        step_time_ms=[float(f"{v:.4g}") for v in step_ms],  # for pooled quantiles
        status=run.status, diverged_at=run.diverged_at, message=run.message,
        outcome=classify(run, plant, spec.band, spec.tail),
        metrics=evaluate(run, spec.convention, steady=_steady(spec.plant),
                         band=plant.success_band if spec.band is None else spec.band),
        info_counts=_info_counts(run.info),
        saturation=saturation(run.u, plant.u_min, plant.u_max, run.diverged_at),
        wall_time_s=wall, build_time_s=build_s, reset_time_s=run.reset_time,
        loop_time_s=run.loop_time, meta=run.meta,
    )
    return record, run_arrays(run)


# ----------------------------------------------------------------------------- executors
def _serial(specs: Iterable[RunSpec]) -> Iterator[tuple[dict, Any]]:
    try:
        for spec in specs:
            yield execute(spec)
    finally:  # the study's built loops are not needed once it ends (notebooks run many)
        clear_loop_cache()


def _processes(specs: Iterable[RunSpec], workers: int) -> Iterator[tuple[dict, Any]]:
    # clean interpreters that never re-run the caller's script (nmpcbench.study.workers)
    with WorkerPool(workers, execute) as pool:
        for _, result in pool.imap_unordered(specs):
            if isinstance(result, WorkerDied):
                yield error_record(result.task, f"the worker process died (exit code "
                                   f"{result.returncode}) while running this run"), None
            else:
                yield result


#: runs a Dask scheduler holds per worker thread at once (more are submitted as they finish)
DASK_IN_FLIGHT = 4


def _dask(specs: Iterable[RunSpec], address: str) -> Iterator[tuple[dict, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed; install the extra: pip "
                          "install 'nmpcbench[dask]'") from None
    with Client(address, set_as_default=False) as client:
        todo = iter(specs)
        threads = max(1, sum(client.nthreads().values()))
        first = [client.submit(execute, s, pure=False)
                 for s in islice(todo, DASK_IN_FLIGHT * threads)]
        pending = as_completed(first, loop=client.loop)
        try:
            for fut in pending:
                nxt = next(todo, None)
                if nxt is not None:
                    pending.add(client.submit(execute, nxt, pure=False))
                yield fut.result()
        finally:
            client.cancel(list(pending.futures))


@dataclass(frozen=True)
class StudyRun:
    """What :func:`run_study` did. Times in seconds."""

    total: int
    resumed: int
    executed: int
    stale: int
    outcomes: dict[str, int]
    wall_s: float
    executor: str
    write_s: float = 0.0  # spent writing records (in this process)


OTHER_CODE = ("refuse", "rerun", "accept")


def _spec_of(study: Study, order: dict[tuple[str, str], tuple[int, _Cell]],
             rec: dict[str, Any]) -> RunSpec | None:
    """The current study's run a record was made for (None: not a run of this study)."""
    found = order.get((rec["variant"], rec["controller"]))
    index = rec["index"]
    if found is None or not isinstance(index, int) or not 0 <= index < study.runs:
        return None
    return _spec(study, found[1], index)


@dataclass(frozen=True)
class Plan:
    """What a run of the study finds in its folder: the keys it resumes, the records it
    replaces (stale), and those made by other code or on another evaluation path."""

    keep: frozenset[str]
    stale: int
    foreign: tuple[tuple[dict[str, Any], list[str]], ...]


def _plan(study: Study, found: dict[str, dict[str, Any]], other_code: str) -> Plan:
    order = _run_order(study)
    here = provenance(study.imports)
    keep, stale, foreign = set(), 0, []
    for key, rec in found.items():
        spec = _spec_of(study, order, rec)
        if spec is None or spec.key != key:
            continue  # a run this study does not have (fewer runs, a removed cell)
        if rec["spec_hash"] == spec.hash:
            differs = path_differences(rec.get("provenance", {}), here)
            if other_code == "accept" or not differs:
                keep.add(key)
                continue
            foreign.append((rec, differs))
        stale += 1
    return Plan(frozenset(keep), stale, tuple(foreign))


def _foreign_error(out: Path, plan: Plan, total: int) -> ConfigError:
    counts = Counter(d for _, differs in plan.foreign for d in differs)
    what = "; ".join(f"{d} ({n} records)" if n < len(plan.foreign) else d
                     for d, n in counts.most_common(4))
    return ConfigError(
        f"{out}: {len(plan.foreign)} of {total} records were made by other code or on another "
        f"evaluation path ({what}): rerun with --other-code rerun to replace them, "
        "--other-code accept to keep them, --overwrite to start the folder afresh, or give a "
        "new --out")


def preflight(study: Study, out: Path, *, other_code: str = "refuse", repair: bool = False
              ) -> Plan:
    """What :func:`run_study` would resume in ``out``, or the ConfigError it would raise: a
    folder of another study, damaged records (without ``repair``), records made by other code
    or on another evaluation path (with ``other_code="refuse"``). Nothing is written."""
    folder.claim(out, study.name)
    found = folder.scan(out)
    if found.damaged and not repair:
        raise folder.damaged_error(out, found.damaged, "run again with --repair to re-run "
                                   f"the {len(found.damaged)} damaged run(s)")
    plan = _plan(study, found.records, other_code)
    if plan.foreign and other_code == "refuse":
        raise _foreign_error(out, plan, count_runs(study))
    return plan


def check_options(workers: int | None, other_code: str) -> int:
    """The worker count (all cores for None), or a ConfigError for a bad count or
    ``other_code``; checked before the results folder is touched."""
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers = {workers!r}: give an integer >= 1")
    if other_code not in OTHER_CODE:
        raise ConfigError(f"other_code = {other_code!r}: use one of {OTHER_CODE}")
    return workers


def run_study(
    study: Study,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    other_code: str = "refuse",
    overwrite: bool = False,
    repair: bool = False,
) -> StudyRun:
    """Execute every run of ``study`` not yet recorded in ``out`` and write its record.

    Runs are made lazily (:func:`iter_runs`): memory does not grow with ``study.runs``. The
    folder is locked for the call (:func:`nmpcbench.study.folder.locked`).

    Args:
        study: a validated study (:func:`nmpcbench.study.load.load_study`).
        out: results folder; existing records with the same run spec are kept (resume). A
            folder holding another study's results is refused.
        workers: local processes (default: all cores; 1 runs serially in this process).
        scheduler: address of a Dask scheduler (``tcp://host:8786``); overrides ``workers``.
        progress: show a progress bar on stderr.
        other_code: what to do with records of the same runs made by other code or on another
            evaluation path (:data:`nmpcbench.study.provenance.EVALUATION_PATH`): ``"refuse"``
            (raise, the default), ``"rerun"`` them, or ``"accept"`` them as they are.
        overwrite: remove the folder's results first (another study's, or other code's).
        repair: re-run the runs whose records are damaged (without it they are refused).

    A study with ``[study.tuning]`` first tunes its ``tune`` cells on the same executor
    (or reuses ``out/tuned.toml``); ``study.json`` then holds the tuned study.
    """
    workers = check_options(workers, other_code)
    out = Path(out)
    with folder.locked(out):
        if overwrite:
            folder.discard(out)
        if study.tuning is not None:  # the tuning phase first (nmpcbench.study.tuning)
            study = _tuned(study, out, workers=workers, scheduler=scheduler,
                           progress=progress, other_code=other_code)
        plan = preflight(study, out, other_code=other_code, repair=repair)
        _write_study_json(out, study)
        total = count_runs(study)
        todo = (s for s in iter_runs(study) if s.key not in plan.keep)
        return _execute_all(study, out, todo, total - len(plan.keep), total, plan.stale,
                            workers=workers, scheduler=scheduler, progress=progress)


def _tuned(study: Study, out: Path, *, workers: int, scheduler: str | None, progress: bool,
           other_code: str) -> Study:
    """The study with its ``tune`` cells tuned (or their ``out/tuned.toml`` reused, as
    ``other_code`` says where other code tuned them)."""
    from nmpcbench.study.tuning import tune_study

    folder.claim(out, study.name)
    return tune_study(study, out, workers=workers, scheduler=scheduler, progress=progress,
                      other_code=other_code)


def _write_study_json(out: Path, study: Study) -> None:
    """``study.json``: the study as run, so that the folder reads without the study file."""
    try:
        (out / "study.json").write_text(json.dumps(study.to_json(), indent=1))
    except OSError as exc:
        raise ConfigError(f"{out}: cannot write study.json ({exc.strerror}); give --out "
                          "a folder you can write to") from None


def _execute_all(study: Study, out: Path, todo: Iterator[RunSpec], n_todo: int, total: int,
                 stale: int, *, workers: int, scheduler: str | None, progress: bool
                 ) -> StudyRun:
    if scheduler:
        runner, executor = _dask(todo, scheduler), f"dask {scheduler}"
    elif workers == 1 or n_todo <= 1:
        runner, executor = _serial(todo), "serial"
    else:
        workers = min(workers, n_todo)
        runner, executor = _processes(todo, workers), f"{workers} processes"
    bar = Progress(n_todo, enabled=progress)
    outcomes: Counter = Counter()
    write_s = 0.0
    t0 = time.perf_counter()
    try:
        for record, arrays in runner:
            tw = time.perf_counter()
            write_record(out, record, arrays)
            write_s += time.perf_counter() - tw
            outcomes[record["outcome"]] += 1
            bar.update(failed=record["outcome"] != "success")
    except ConfigError as exc:
        raise ConfigError(f"{study.path}: a run stopped the study: {exc}") from None
    finally:
        bar.close()
        if hasattr(runner, "close"):
            runner.close()
    return StudyRun(total, total - n_todo, n_todo, stale, dict(outcomes),
                    time.perf_counter() - t0, executor, write_s)


def load_records(out: str | Path, study: Study) -> list[dict[str, Any]]:
    """The records of ``study``'s runs found in ``out`` (those matching the current spec), in
    the order of :func:`iter_runs`. A damaged record is refused, named, with the fix."""
    out = Path(out)
    found = folder.scan(out)
    if found.damaged:
        raise folder.damaged_error(out, found.damaged, "re-run it with `nmpcbench run "
                                   f"STUDY.toml --out {out} --repair`")
    order = _run_order(study)
    kept = []
    for key, rec in found.records.items():
        spec = _spec_of(study, order, rec)
        if spec is not None and spec.key == key and rec["spec_hash"] == spec.hash:
            kept.append(((rec["index"], order[(rec["variant"], rec["controller"])][0]), rec))
    return [rec for _, rec in sorted(kept, key=lambda x: x[0])]


def load_study_dir(out: str | Path) -> Study:
    """The study a results folder was produced by (its ``study.json``)."""
    path = Path(out) / "study.json"
    if not path.exists():
        raise ConfigError(f"{out}: no study.json here; give the --out folder of `nmpcbench run`")
    return Study.from_json(json.loads(path.read_text()))
