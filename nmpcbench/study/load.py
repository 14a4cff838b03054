"""Loading a study to run it: the file validated, then every cell built once (the dry run).

:func:`nmpcbench.study.config.read_study` reads and validates the tables (plants built,
parameters validated by the controllers' Config). :func:`dry_run` then builds every controller
against every variant's plant, construction only, so that what only a build can see (a
plant-dependent default, a missing table row, a horizon too long for the plant) is refused with
one line before any run starts or anything is written. The runs build the same cells again, in
their workers; within :func:`nmpcbench.core.checking.checking` nothing is compiled here, and
what only the runs need and no configuration can make fail is left to them.

:func:`load_study` (``nb.load_study``) and :func:`study_from_tables` (``nb.Study.build``) are
the two together; ``build=False`` skips the dry run (reading a study whose cells need not run).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from nmpcbench.core.checking import checking
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.simulate import ClosedLoop, prediction_model
from nmpcbench.plugins import registry
from nmpcbench.study.config import read_study, read_tables
from nmpcbench.study.runner import cell_params
from nmpcbench.study.spec import Study, Variant


def _build_cell(study: Study, v: Variant, label: str) -> None:
    """Build controller ``label`` against ``v``'s plant; a failure is a ConfigError naming
    the study file, the variant and the controller."""
    c = study.controller(label)
    where = f"{study.path}: variant {v.label!r}, controller {label!r}"
    plant = registry.create_plant(v.plant, v.case, v.noise, **v.overrides)
    ctrl = registry.create_controller(c.name, cell_params(study, v, label), where=where)
    try:
        ClosedLoop(plant, ctrl, model=prediction_model(plant, c.model))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except Exception as exc:  # a cell that cannot be built cannot run either
        first = (str(exc).strip().splitlines() or [""])[0]
        raise ConfigError(f"{where}: building it raised {type(exc).__name__}: "
                          f"{first}") from None


def dry_run(study: Study) -> None:
    """Build every (variant, controller) cell of ``study`` once, without running it (module
    docstring); the first that cannot be built raises a ConfigError."""
    with checking():
        for v in study.variants:
            for label in v.controllers:
                _build_cell(study, v, label)


def load_study(path: str | Path, *, runs: int | None = None, seed: int | None = None,
               build: bool = True, force: bool = False) -> Study:
    """Read and validate a study file (:func:`nmpcbench.study.config.read_study`: a path or a
    shipped study's name; ``runs``/``seed`` override its values; ``force`` lifts the size
    caps) and, with ``build`` (default), :func:`dry_run` it, so that a bad name, value or
    plant-dependent default fails before any run starts."""
    study = read_study(path, runs=runs, seed=seed, force=force)
    if build:
        dry_run(study)
    return study


def study_from_tables(study: Mapping[str, Any], variants: Sequence[Mapping[str, Any]],
                      controllers: Sequence[Mapping[str, Any]], *, base: str | Path = ".",
                      build: bool = True, force: bool = False) -> Study:
    """A study built in Python from the tables a study file holds, validated as a file is
    (:func:`nmpcbench.study.config.read_tables`) and, with ``build``, :func:`dry_run`."""
    out = read_tables(study, variants, controllers, base=base, force=force)
    if build:
        dry_run(out)
    return out
