"""Which code made a run: package version, a hash of the source, the evaluation path.

Every record carries :func:`provenance`. Its ``source_hash`` digests every file of the packages
that can change a run's numbers: the framework itself, the package of every registered plant,
controller and estimator entry point (the shipped ``nmpcbench.plants`` and
``nmpcbench.controllers`` included, wherever the install put them) and the modules a study lists
in ``[study] imports``. A resumed study compares it with the records it finds, so records of
other code are never mixed silently with new ones (:func:`nmpcbench.study.runner.run_study`).

The hash covers file contents (sorted by path relative to each package root; caches and compiled
libraries excluded), not file times: reinstalling the same code gives the same hash. Where the
roots lie in a git checkout, the record also names its commit and whether files under the roots
differ from it (``commit``, ``commit_dirty``; both None outside a checkout): the hash says whether
two runs had the same code, the commit where to find it. ``platform`` and ``cpu`` name the
machine (figures and the study page print them; timings depend on them). The keys of
:data:`EVALUATION_PATH` (source, evaluation path, compiler and its flags, casadi and numpy
versions, CPU feature flags) decide the numbers: a resume compares all of them.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import subprocess
from functools import cache
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

import nmpcbench
from nmpcbench.compute.codegen import find_compiler
from nmpcbench.plugins.registry import GROUPS

_SKIP_DIRS = {"__pycache__", ".mypy_cache", ".pytest_cache", ".ruff_cache"}
_SKIP_SUFFIXES = {".pyc", ".pyo", ".so", ".o", ".tmp"}


def _package_root(module: str) -> Path | None:
    """The outermost package directory holding ``module`` (or the module file itself)."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or spec.origin in (None, "built-in", "frozen"):
        return None
    path = Path(spec.origin).resolve()
    if path.name != "__init__.py" and not (path.parent / "__init__.py").exists():
        return path  # a plain module
    root = path.parent
    while (root.parent / "__init__.py").exists():
        root = root.parent
    return root


def _files(root: Path) -> list[Path]:
    if root.is_file():
        return [root]
    out = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = sorted(d for d in dirnames if d not in _SKIP_DIRS and not d.startswith("."))
        out += [Path(dirpath) / f for f in sorted(filenames)
                if Path(f).suffix not in _SKIP_SUFFIXES and not f.startswith(".")]
    return out


@cache
def source_roots(imports: tuple[str, ...] = ()) -> tuple[Path, ...]:
    """The package roots whose files the source hash covers."""
    modules = ["nmpcbench", *imports]
    for group in GROUPS.values():
        modules += [ep.module for ep in entry_points(group=group)]
    roots = {r for r in (_package_root(m) for m in modules) if r is not None}
    # a package nested in another root (a regular install puts plugins inside nmpcbench/) is
    # covered by it
    return tuple(sorted(r for r in roots if not any(o != r and o in r.parents for o in roots)))


@cache
def source_hash(imports: tuple[str, ...] = ()) -> str:
    """Digest of the files under :func:`source_roots` (16 hex digits)."""
    h = hashlib.sha256()
    for root in source_roots(imports):
        base = root.parent if root.is_file() else root
        for path in _files(root):
            h.update(f"{root.name}/{path.relative_to(base).as_posix()}\0".encode())
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:16]


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        res = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout if res.returncode == 0 else None


@cache
def commit(imports: tuple[str, ...] = ()) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the git checkout holding the source roots; (None, None) outside one.

    ``dirty``: a tracked file under the roots differs from the commit, or an untracked one
    (not ignored) lies there.
    """
    roots = [r if r.is_dir() else r.parent for r in source_roots(imports)]
    head = _git(["rev-parse", "HEAD"], roots[0]) if roots else None
    if head is None:
        return None, None
    status = _git(["status", "--porcelain", "--", *map(str, roots)], roots[0])
    return head.strip(), None if status is None else bool(status.strip())


@cache
def cpu() -> str:
    """The processor's model name (``/proc/cpuinfo`` on Linux, else :func:`platform.processor`)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


@cache
def cpu_flags() -> str:
    """Digest (16 hex digits) of the processor's feature flags (``/proc/cpuinfo``; on other
    systems the machine and processor names): code generated with ``-march=native`` and
    libraries that dispatch on them (FMA, AVX) give other numbers elsewhere."""
    text = f"{platform.machine()} {platform.processor()}"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                text = " ".join(sorted(line.split(":", 1)[1].split()))
                break
    except OSError:
        pass
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@cache
def compiler_version(compiler: str | None) -> str:
    """The first line of ``compiler --version`` ("none" without a compiler)."""
    if compiler is None:
        return "none"
    try:
        res = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (res.stdout.strip().splitlines() or ["unknown"])[0]


#: the provenance keys that decide a run's numbers on one machine: a resumed study compares
#: them with each record's (:func:`path_differences`)
EVALUATION_PATH = ("source_hash", "eval_path", "compiler", "compiler_version", "cflags",
                   "casadi", "numpy", "cpu_flags")


def path_differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """``"key old -> new"`` for every :data:`EVALUATION_PATH` key in which two provenances
    differ (a key an older record lacks is not compared)."""
    return [f"{k} {old[k]!r} -> {new.get(k)!r}" for k in EVALUATION_PATH
            if k in old and old[k] != new.get(k)]


def provenance(imports: tuple[str, ...] = ()) -> dict[str, Any]:
    """What a record says about the code and the machine that made it."""
    head, dirty = commit(tuple(imports))
    return {
        "version": nmpcbench.__version__,
        "source_hash": source_hash(tuple(imports)),
        "commit": head, "commit_dirty": dirty,
        "eval_path": os.environ.get("NMPCBENCH_EVAL_PATH", "auto"),
        "compiler": find_compiler() or "none",
        "compiler_version": compiler_version(find_compiler()),
        "cpu_flags": cpu_flags(),
        "cflags": os.environ.get("NMPCBENCH_CFLAGS", ""),
        "casadi": getattr(ca, "__version__", "?"), "numpy": np.__version__,
        "python": platform.python_version(), "machine": platform.machine(),
        "platform": platform.platform(), "cpu": cpu(),
        "cores": os.cpu_count(),
    }
