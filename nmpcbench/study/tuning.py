"""The tuning phase of a study: every controller with a ``tune`` key is tuned on every variant
it runs on, with the same budget on the same held-out seeds, before any evaluation run.

Per (variant, controller) cell: ``[study.tuning] budget // len(seeds)`` candidates (with
``racing``, a ``success+`` metric's default, at least that many: a candidate that can no
longer win stops early and the runs saved buy more, :mod:`nmpcbench.study.tuning_race`), each
scored from its closed-loop runs on the tuning seeds by ``metric``
(:mod:`nmpcbench.study.tuning_metric`: the mean criterion, a run that diverged, errored or
has a non-finite criterion scoring ``penalty``; or ``success+...``: failed runs first, then
the criterion), searched by the study's
sampler (:mod:`nmpcbench.study.samplers`). The candidates' runs are ordinary runs of the
study's executor (:func:`nmpcbench.study.runner.execute`: serial, local processes or Dask),
evaluated in batches whose scores are told in order, so the tuned parameters depend on the
study alone, not on the executor or the number of workers.

The results land in ``OUT/tuned.toml`` (:data:`TUNED_FILE`), written after each cell, with
the budget, seeds, metric, sampler, best value and a hash of what determined each cell
(:func:`cell_basis`: the tuner's version, its plant, scenario, controller and fixed
parameters, its space, the tuning settings and its untuned start point; the start point and
space are written beside the hash). A resumed study reuses a cell whose hash is unchanged
instead of tuning it again, and tunes it again, saying which of these differ, otherwise (a
file written by an older tuner is tuned again as a whole). The tuned parameters then
override the cell's parameters in the evaluation runs (``Variant.controller_params``), and
:attr:`Study.tuned` carries them to ``study.json``, the summary, the tables and the
DataFrames.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import tomllib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import described
from nmpcbench.plugins.space import Dimension
from nmpcbench.study import runner
from nmpcbench.study.provenance import EVALUATION_PATH, path_differences, provenance
from nmpcbench.study.samplers import Params, search
from nmpcbench.study.spec import Study, Tuned, Tuning, Variant
from nmpcbench.study.tuning_metric import band_edge, candidate_score
from nmpcbench.study.tuning_race import Race
from nmpcbench.study.workers import WorkerDied, WorkerPool

TUNED_FILE = "tuned.toml"
#: the tuner's version, part of every cell's hash: raised when the same study would tune
#: differently (2: NMPC cells start from their resolved default horizon)
TUNER_VERSION = 2

Evaluate = Callable[[list[runner.RunSpec]], list[dict[str, Any]]]


def score_run(spec: runner.RunSpec) -> dict[str, Any]:
    """One tuning run: its status, outcome, criteria and the criteria of a run on the success
    band's edge (:func:`~nmpcbench.study.tuning_metric.band_edge`; the trajectories stay in
    the worker)."""
    record, arrays = runner.execute(spec)
    edge: dict[str, float] = {}
    if arrays is not None:
        columns = (record.get("meta") or {}).get("criteria_columns")
        edge = band_edge(runner.plant_of(spec).info, arrays["t"], spec.convention, spec.band,
                         columns)
    return {"status": record.get("status"), "outcome": record.get("outcome"),
            "metrics": record.get("metrics", {}), "edge": edge}


# ----------------------------------------------------------------------------- executors
@contextmanager
def evaluator(workers: int = 1, scheduler: str | None = None) -> Iterator[Evaluate]:
    """A function evaluating a list of runs on the executor, results in the list's order."""
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs dask.distributed; install the extra: pip "
                              "install 'nmpcbench[dask]'") from None
        with Client(scheduler, set_as_default=False) as client:
            yield lambda specs: list(client.gather(client.map(score_run, specs, pure=False)))
    elif workers > 1:
        with WorkerPool(workers, score_run) as pool:
            def on_pool(specs: list[runner.RunSpec]) -> list[dict[str, Any]]:
                out: list[dict[str, Any]] = [{}] * len(specs)
                for i, res in pool.imap_unordered(specs):
                    out[i] = ({"status": "error", "metrics": {}}
                              if isinstance(res, WorkerDied) else res)
                return out
            yield on_pool
    else:
        try:
            yield lambda specs: [score_run(s) for s in specs]
        finally:
            runner.clear_loop_cache()


# ----------------------------------------------------------------------------- one cell
def cell_basis(study: Study, v: Variant, label: str, start: Params | None
               ) -> dict[str, Any]:
    """What the tuning of one cell depends on: the tuner's version, the cell's run (plant,
    scenario, controller, fixed parameters), the searched space, the tuning settings (budget,
    seeds, metric, sampler and its seed, batch, penalty) and the untuned start point."""
    assert study.tuning is not None
    base = runner.cell_run(study, v, label, 0, 0)
    settings = dataclasses.asdict(study.tuning)
    if not settings["racing"]:  # the hash of a cell tuned before racing existed still holds
        del settings["racing"]
    return {"tuner": TUNER_VERSION, "run": base.hash,
            "space": list(study.controller(label).tune),
            "tuning": settings, "start": start}


def cell_hash(basis: dict[str, Any]) -> str:
    """Digest of a cell's :func:`cell_basis` (a change tunes the cell again)."""
    return hashlib.sha256(json.dumps(basis, sort_keys=True).encode()).hexdigest()[:16]


def cell_dims(study: Study, label: str) -> list[Dimension]:
    """The searched dimensions of controller ``label``."""
    return [Dimension.from_json(d) for d in study.controller(label).tune]


def tune_cell(study: Study, v: Variant, label: str, evaluate: Evaluate,
              progress: Callable[[int, float], None] | None = None, *,
              start: Params | None = None) -> Tuned:
    """Tune controller ``label`` on variant ``v`` from ``start`` (its untuned parameters,
    :func:`untuned_point`; None: the sampler's own first candidates); see the module
    docstring."""
    t = study.tuning
    assert t is not None
    dims = cell_dims(study, label)
    k = len(t.seeds)

    def objective(batch: list[Params]) -> list[float]:
        specs = [runner.cell_run(study, v, label, s, j, p)
                 for j, p in enumerate(batch) for s in t.seeds]
        scores = evaluate(specs)
        return [candidate_score(scores[j * k:(j + 1) * k], t.metric, t.penalty)
                for j in range(len(batch))]

    if not t.racing:
        found = search(dims, objective, t.candidates, sampler=t.sampler, seed=t.sampler_seed,
                       batch=t.batch, progress=progress, start=start)
        return Tuned(v.label, label, found.params, found.value, found.evaluated,
                     runs=found.evaluated * k)
    race = Race(lambda triples: evaluate([runner.cell_run(study, v, label, s, j, p)
                                          for p, j, s in triples]),
                t.seeds, t.budget, t.metric, t.penalty)
    found = search(dims, race, t.candidates, sampler=t.sampler, seed=t.sampler_seed,
                   batch=t.batch, progress=progress, start=start, room=race.room)
    return Tuned(v.label, label, found.params, found.value, found.evaluated, runs=race.runs,
                 pruned=race.pruned, pruned_runs=race.pruned_runs)


def untuned_point(study: Study, v: Variant, label: str, dims: Sequence[Dimension]
                  ) -> Params | None:
    """The cell's parameters as they would run untuned, for the searched keys: the study's
    value, else what the built controller reports (``describe()``: its plant-derived or
    table defaults; for a key left automatic (None), such as NMPC's horizon, the value it
    resolved, reported as ``KEY_used``). None where a key has no single value inside its
    range (unequal per-channel gains, a resolved horizon outside the searched range): then
    the search starts without it."""
    from nmpcbench.core.checking import checking
    from nmpcbench.core.simulate import ClosedLoop

    spec = runner.cell_run(study, v, label, 0, 0)
    params = spec.controller_params()
    try:
        # construction only: nothing to compile, no choice only the runs need
        with checking():
            from nmpcbench.plugins import registry

            loop = ClosedLoop(runner.plant_of(spec),
                              registry.create_controller(spec.controller_name, params))
        reported = described(loop.controller)
    except Exception:  # a cell that cannot be built fails its runs, and says so there
        return None
    point: Params = {}
    for d in dims:
        value = params.get(d.name, reported.get(d.name))
        if value is None:  # an automatic choice: the value the built controller resolved
            value = reported.get(f"{d.name}_used")
        if isinstance(value, list | tuple) and len(value) >= 1 and len(set(value)) == 1:
            value = value[0]  # one value for every channel
        if d.kind == "choice":
            if value not in d.choices:
                return None
        elif isinstance(value, bool) or not isinstance(value, int | float):
            return None
        elif not d.low <= value <= d.high or (d.kind == "int" and value != int(value)):
            return None
        point[d.name] = int(value) if d.kind == "int" else value
    return point


# ----------------------------------------------------------------------------- the phase
def tuned_cells(study: Study) -> list[tuple[Variant, str]]:
    """The (variant, controller label) cells a study tunes."""
    return [(v, lab) for v in study.variants for lab in v.controllers
            if study.controller(lab).tune]


def tune_study(study: Study, out: str | Path | None, *, workers: int = 1,
               scheduler: str | None = None, progress: bool = True,
               other_code: str = "refuse") -> Study:
    """``study`` with its tuned cells' parameters chosen (or reused from ``out``'s
    ``tuned.toml``) and merged into the variants; unchanged without tuning.

    A recorded cell whose hash is unchanged but which other code tuned (another source hash
    or evaluation path, :data:`nmpcbench.study.provenance.EVALUATION_PATH`, as for a run's
    record) is handled by ``other_code``: ``"refuse"`` (ConfigError before anything runs),
    ``"rerun"`` (tuned again) or ``"accept"`` (its parameters kept)."""
    cells = tuned_cells(study)
    if study.tuning is None or not cells or study.tuned:
        return study
    path = Path(out) / TUNED_FILE if out is not None else None
    kept = read_tuned(path) if path is not None else {}
    here = {k: v for k, v in provenance(study.imports).items() if k in EVALUATION_PATH}
    bases = _bases(study, cells)
    if other_code == "refuse":
        _refuse_other_code(path, kept, {k: b for k, (_, b) in bases.items()}, here)
    done: dict[tuple[str, str], tuple[dict[str, Any], Tuned]] = {}
    paths: dict[tuple[str, str], dict[str, Any]] = {}
    with evaluator(workers, scheduler) as evaluate:
        for v, label in cells:
            key, (start, basis) = (v.label, label), bases[(v.label, label)]
            old = kept.get(key)
            differs = [] if old is None else path_differences(old[2].get("path", {}), here)
            if old is not None and _reusable(old, basis, differs, other_code):
                done[key], paths[key] = (basis, old[1]), old[2].get("path", {})
                continue
            if progress:
                _announce(study, v, label, path, old, basis, differs)
            done[key] = (basis, tune_cell(study, v, label, evaluate, start=start))
            paths[key] = here
            if path is not None:
                write_tuned(path, study, list(done.values()), paths=paths)
    return apply_tuned(study, tuple(done[(v.label, lab)][1] for v, lab in cells))


def _reusable(old: tuple[str, Tuned, dict[str, Any]], basis: dict[str, Any],
              differs: list[str], other_code: str) -> bool:
    """Whether a recorded cell is reused: its hash unchanged, and the same code tuned it (or
    ``other_code = "accept"``)."""
    return old[0] == cell_hash(basis) and (not differs or other_code == "accept")


def _bases(study: Study, cells: Sequence[tuple[Variant, str]]
           ) -> dict[tuple[str, str], tuple[Params | None, dict[str, Any]]]:
    """Per cell its untuned start point and :func:`cell_basis` (what its hash covers)."""
    out = {}
    for v, label in cells:
        start = untuned_point(study, v, label, cell_dims(study, label))
        out[(v.label, label)] = (start, cell_basis(study, v, label, start))
    return out


def _announce(study: Study, v: Variant, label: str, path: Path | None,
              old: tuple[str, Tuned, dict[str, Any]] | None, basis: dict[str, Any],
              differs: list[str]) -> None:
    """The progress line of a cell about to be tuned (and why again, where it was)."""
    t = study.tuning
    assert t is not None
    why = "" if old is None else f" again ({path}: {_why_again(old, basis, differs)})"
    print(f"tuning {label!r} on {v.label!r}{why}: {plan(t)} ({t.sampler})", file=sys.stderr,
          flush=True)


def _why_again(old: tuple[str, Tuned, dict[str, Any]], basis: dict[str, Any],
               differs: list[str]) -> str:
    """Why a recorded cell is tuned again: other code tuned it, or its basis changed."""
    if old[0] == cell_hash(basis):
        return "tuned by other code: " + "; ".join(differs)
    return f"tuned with a different {_changed(old[2], basis)}"


def _refuse_other_code(path: Path | None, kept: dict[tuple[str, str], Any],
                       bases: dict[tuple[str, str], dict[str, Any]], here: dict[str, Any]
                       ) -> None:
    """ConfigError where a recorded cell that would be reused (its hash unchanged) was tuned
    by other code: its parameters were chosen by closed loops this code may not reproduce."""
    for (variant, label), basis in bases.items():
        old = kept.get((variant, label))
        if old is None or old[0] != cell_hash(basis):
            continue  # tuned again in any case
        differs = path_differences(old[2].get("path", {}), here)
        if differs:
            raise ConfigError(
                f"{path}: {label!r} on {variant!r} was tuned by other code or on another "
                f"evaluation path ({'; '.join(differs[:3])}): rerun with --other-code rerun "
                "to tune it again, --other-code accept to keep its parameters, --overwrite to "
                "start the folder afresh, or give a new --out")


def plan(t: Tuning) -> str:
    """What a cell's tuning will evaluate: ``16 candidates x 3 seeds``, or with racing
    ``>= 9 candidates x 5 seeds, raced (budget 48 runs)``."""
    if not t.racing:
        return f"{t.candidates} candidates x {len(t.seeds)} seeds"
    return (f">= {t.candidates} candidates x {len(t.seeds)} seeds, raced (budget {t.budget} "
            "runs)")


def _changed(recorded: dict[str, Any], basis: dict[str, Any]) -> str:
    """Which part of a cell's basis differs from what ``tuned.toml`` recorded for it."""
    if recorded.get("tuner") != basis["tuner"]:
        return f"tuner (version {recorded.get('tuner', 'before 2')}, now {basis['tuner']})"
    t = basis["tuning"]
    parts = [k for k in ("budget", "seeds", "metric", "sampler", "sampler_seed", "batch",
                         "penalty")
             if _plain(recorded.get(k)) != _plain(t[k])]
    if recorded.get("racing", False) != t.get("racing", False):
        parts.append("racing")
    if _plain(recorded.get("start", "none")) != _plain(basis["start"] or "none"):
        parts.append("start point")
    if _plain(recorded.get("space")) != _plain(_space_toml(basis["space"])):
        parts.append("space")
    return ", ".join(parts) or "plant, scenario or controller parameters"


def _plain(value: Any) -> Any:
    return json.loads(json.dumps(value, sort_keys=True, default=list))


def apply_tuned(study: Study, tuned: Sequence[Tuned]) -> Study:
    """``study`` whose variants run the tuned parameters (over the cells' own)."""
    by_cell = {(x.variant, x.controller): x.params for x in tuned}
    variants = []
    for v in study.variants:
        cp = {lab: dict(p) for lab, p in v.controller_params.items()}
        for lab in v.controllers:
            if (v.label, lab) in by_cell:
                cp[lab] = {**cp.get(lab, {}), **by_cell[(v.label, lab)]}
        variants.append(dataclasses.replace(v, controller_params=cp))
    return dataclasses.replace(study, variants=tuple(variants), tuned=tuple(tuned))


# ----------------------------------------------------------------------------- tuned.toml
def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml(x) for x in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(x)}" for k, x in value.items()) + " }"
    raise TypeError(f"cannot write {value!r} as TOML")


def _space_toml(space: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """A space's dimensions as TOML can hold them (no None, no empty choices)."""
    return [{k: list(x) if isinstance(x, tuple) else x for k, x in d.items()
             if x is not None and x != () and x != []} for d in space]


def write_tuned(path: Path, study: Study, cells: Sequence[tuple[dict[str, Any], Tuned]],
                paths: dict[tuple[str, str], dict[str, Any]] | None = None) -> None:
    """``tuned.toml``: the tuning settings and one ``[[cell]]`` per tuned cell, with what
    its tuning depended on (:func:`cell_basis`: its hash, start point and space) and, where
    ``paths`` gives it, the evaluation path that tuned it (compared on resume)."""
    t = study.tuning
    assert t is not None
    lines = [f"# Tuned parameters of study {study.name!r} (nmpcbench.study.tuning): a cell is "
             "reused while its hash (tuner, run, space, settings, start) is unchanged",
             f"tuner = {TUNER_VERSION}", f"budget = {t.budget}",
             f"seeds = {_toml(list(t.seeds))}", f"metric = {_toml(t.metric)}",
             f"sampler = {_toml(t.sampler)}", f"sampler_seed = {t.sampler_seed}",
             f"batch = {t.batch}", f"penalty = {_toml(t.penalty)}",
             f"racing = {_toml(t.racing)}", ""]
    for basis, x in cells:
        start = basis["start"]
        lines += ["[[cell]]", f"variant = {_toml(x.variant)}",
                  f"controller = {_toml(x.controller)}", f"hash = {_toml(cell_hash(basis))}",
                  f"value = {_toml(x.value)}", f"candidates = {x.candidates}",
                  f"runs = {x.runs}", f"pruned = {x.pruned}",
                  f"pruned_runs = {x.pruned_runs}", f"params = {_toml(x.params)}",
                  "start = " + ('"none"' if start is None else _toml(start)),
                  f"space = {_toml(_space_toml(basis['space']))}"]
        code = (paths or {}).get((x.variant, x.controller))
        lines += ([f"path = {_toml(code)}"] if code else []) + [""]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)


def read_tuned(path: Path) -> dict[tuple[str, str], tuple[str, Tuned, dict[str, Any]]]:
    """The cells of a ``tuned.toml`` (none if the file does not exist): per cell its hash,
    its tuned parameters and what it recorded of its basis (start, space, the file's
    settings; missing in a file of an older tuner)."""
    if not path.exists():
        return {}
    try:
        data = tomllib.loads(path.read_text())
        keys: tuple[str, ...] = ("tuner", "budget", "seeds", "metric", "sampler",
                                 "sampler_seed", "batch", "penalty", "racing")
        head: dict[str, Any] = {k: data[k] for k in keys if k in data}
        return {(c["variant"], c["controller"]): (
            c["hash"], Tuned(c["variant"], c["controller"], dict(c["params"]),
                             float(c["value"]), int(c["candidates"]),
                             runs=int(c.get("runs", 0)), pruned=int(c.get("pruned", 0)),
                             pruned_runs=int(c.get("pruned_runs", 0))),
            {**head, **{k: c[k] for k in ("start", "space", "path") if k in c}})
            for c in data.get("cell", [])}
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read the tuned parameters ({exc}); delete the "
                          "file to tune again") from None
