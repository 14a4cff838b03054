"""The measurements a regression baseline is derived from (:mod:`.baseline_record`).

Each measurement is a complete run of the study into its own folder, in its own fresh process
(the evaluation-path environment is per process; ``max_tasks_per_child=1`` keeps no state from
one measurement to the next), ``workers`` of them at once:

- **recorded**: the study's seeds on the default path (the values);
- **repeat**: the same again, in another process (the exact tier's tolerance);
- **path**: the same seeds on one alternative path: ``interpreted`` / ``compiled`` / ``auto``
  (``NMPCBENCH_EVAL_PATH``), ``cflags=FLAGS`` (``NMPCBENCH_CFLAGS``, see
  :mod:`nmpcbench.compute.codegen`), or ``ulp=K``: every variant's initial state moved by K
  units in the last place, the rounding difference another machine's libm would make, which
  also reaches cells whose code no compiler flag touches (interpreted CasADi, numpy);
- **seed**: the study on another base seed, default path.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import re
import tempfile
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from nmpcbench.compute.codegen import PATHS
from nmpcbench.core.errors import ConfigError
from nmpcbench.study.config import Study
from nmpcbench.study.load import load_study
from nmpcbench.study.plants import variant_plant
from nmpcbench.study.summary import Summary, summarize_dir

DEFAULT_PATHS = ("interpreted", "cflags=-O0", "cflags=-O3 -march=native", "cflags=-O2 -mfma",
                 "cflags=-O2 -ffast-math", "ulp=+1", "ulp=-1", "ulp=+2")
DEFAULT_SEEDS = (1000, 2000, 3000, 4000, 5000, 6000)
ENV = ("NMPCBENCH_EVAL_PATH", "NMPCBENCH_CFLAGS")


def check_path(path: str) -> str:
    """``path`` if it is a valid path spec (see the module docstring), else a ConfigError."""
    kind, _, arg = path.partition("=")
    ok = (path in PATHS) or (kind == "cflags" and arg.strip()) or (
        kind == "ulp" and arg.lstrip("+-").isdigit() and int(arg) != 0)
    if not ok:
        raise ConfigError(f"--path {path!r}: give one of {list(PATHS)}, cflags=FLAGS (e.g. "
                          "'cflags=-O0') or ulp=K (K a nonzero integer, e.g. ulp=+1)")
    return path


def _nudged(study: Study, k: int) -> Study:
    """``study`` with every variant's initial state moved by ``k`` units in the last place
    (the x0 of its plant's typed description: the same plant, built once, its runs use)."""
    variants = []
    for v in study.variants:
        x0 = np.asarray(variant_plant(v).info.x0, float)
        for _ in range(abs(k)):
            x0 = np.nextafter(x0, math.copysign(math.inf, k))
        variants.append(replace(v, overrides={**v.overrides, "x0": [float(x) for x in x0]}))
    return replace(study, variants=tuple(variants))


def _job(study_file: str, seed: int, runs: int | None, path: str, out: str) -> str:
    """One measurement (in a fresh worker process: the environment is its own)."""
    from nmpcbench.study.runner import run_study

    for key in ENV:
        os.environ.pop(key, None)
    kind, _, arg = path.partition("=")
    if path in PATHS:
        os.environ["NMPCBENCH_EVAL_PATH"] = path
    elif kind == "cflags":
        os.environ["NMPCBENCH_CFLAGS"] = arg
    study = load_study(study_file, runs=runs, seed=seed)
    if kind == "ulp":
        study = _nudged(study, int(arg))
    run_study(study, out, workers=1, progress=False)
    return out


@dataclass(frozen=True)
class Measurement:
    """One run of the study: ``role`` is ``recorded``, ``repeat``, ``path`` or ``seed``."""

    role: str
    label: str
    seed: int
    path: str
    summary: Summary
    runs: dict[tuple[str, str], dict[int, dict]]  # (comparison, controller) -> seed -> record


def measure(study_file: str | Path, *, seed: int | None = None, runs: int | None = None,
            paths: Sequence[str] = DEFAULT_PATHS, seeds: Sequence[int] = DEFAULT_SEEDS,
            workers: int = 1, keep: str | Path | None = None,
            log=print) -> list[Measurement]:
    """Run every measurement (the recorded one first in the result). ``keep``: a folder to
    keep the results in (an existing one resumes); default a temporary folder."""
    base = load_study(study_file, runs=runs, seed=seed)
    for p in paths:
        check_path(p)
    if len(set(paths)) < len(paths) or len(set(seeds)) < len(seeds):
        raise ConfigError(f"--path {list(paths)} / --seeds {list(seeds)}: each at most once")
    if base.seed in seeds:
        raise ConfigError(f"--seeds must differ from the recorded base seed {base.seed}")
    jobs = [("recorded", "recorded", base.seed, "auto"), ("repeat", "repeat", base.seed, "auto")]
    jobs += [("path", f"path {p}", base.seed, p) for p in paths]
    jobs += [("seed", f"seed {s}", int(s), "auto") for s in seeds]
    with tempfile.TemporaryDirectory(prefix="nmpcbench-baseline-") as tmp:
        root = Path(keep) if keep else Path(tmp)
        folders = [str(root / re.sub(r"[^A-Za-z0-9.=+-]+", "_", label)) for _, label, _, _ in jobs]
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max(1, workers), mp_context=ctx, max_tasks_per_child=1) as ex:
            futures = [ex.submit(_job, str(study_file), s, runs, p, out)
                       for (_, _, s, p), out in zip(jobs, folders, strict=True)]
            for (_, label, _, _), fut in zip(jobs, futures, strict=True):
                fut.result()
                log(f"  measured: {label}")
        out = []
        for (role, label, s, p), folder in zip(jobs, folders, strict=True):
            _, records, summary = summarize_dir(folder)
            cells: dict[tuple[str, str], dict[int, dict]] = {}
            for r in records:
                cells.setdefault((r["variant"], r["controller"]), {})[r["seed"]] = r
            out.append(Measurement(role, label, s, p, summary, cells))
    return out
