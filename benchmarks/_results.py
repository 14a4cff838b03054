"""Shared by the benchmark scripts (run as ``python benchmarks/NAME.py``, so this folder is on
``sys.path``): where and how a benchmark's results are written.

``benchmarks/results/`` is committed (the numbers the README and the notes cite): a script
writes there only with ``--record``. Without it, its results go to ``--out`` if given,
else to ``results/benchmarks/NAME`` (``results/`` is not tracked). Every write is atomic (a
temporary file in the same folder, then ``os.replace``), so an interrupted script never leaves
a half-written or a rewritten committed file.

A script calls ``add_output_args(parser, "NAME.json")`` once, then ``output_path(args)`` for
its main file (and ``output_path(args, "other.png")`` for a file written beside it) and
``write_results`` / ``atomic_path`` to write.
"""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RECORDED = HERE / "results"
"""The committed results folder: written only with ``--record``."""
SCRATCH = HERE.parent / "results" / "benchmarks"
"""Where results go without ``--record`` or ``--out`` (``results/`` is gitignored)."""


def add_output_args(parser: argparse.ArgumentParser, name: str) -> None:
    """Add ``--out PATH`` and ``--record`` (mutually exclusive) to ``parser``; ``name`` is the
    main file's name (e.g. ``"bench_loop.json"``), written under ``benchmarks/results/`` with
    ``--record`` and under ``results/benchmarks/`` by default."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--out", type=Path, default=None,
                       help=f"write the results here (default: {SCRATCH.parent.name}/"
                            f"{SCRATCH.name}/{name}, not tracked by git)")
    group.add_argument("--record", action="store_true",
                       help=f"write the committed benchmarks/results/{name} (only for numbers "
                            "meant to be committed)")
    parser.set_defaults(output_name=name)


def default_path(name: str, record: bool) -> Path:
    """Where ``name`` goes without ``--out``: ``benchmarks/results/NAME`` when ``record``,
    else ``results/benchmarks/NAME``."""
    return (RECORDED if record else SCRATCH) / name


def output_path(args: argparse.Namespace, name: str | None = None) -> Path:
    """The main output file of ``args`` (parsed by a parser given ``add_output_args``): ``--out``
    if given, else ``default_path``. With ``name``, the file of that name beside it (a figure
    next to the JSON)."""
    main = (Path(args.out) if args.out is not None
            else default_path(args.output_name, args.record))
    return main if name is None else main.with_name(name)


@contextmanager
def atomic_path(out: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``out`` (same suffix, so writers that infer the format from
    it work) and move it onto ``out`` when the block ends without an error; on an error the
    temporary file is removed and ``out`` is untouched. Parent folders are created."""
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(out: str | Path, text: str) -> Path:
    """Write ``text`` to ``out`` atomically; returns the path."""
    with atomic_path(out) as tmp:
        tmp.write_text(text)
    return Path(out)


def write_results(out: str | Path, result: dict[str, Any], indent: int = 1,
                  default: Any = None) -> Path:
    """Write ``result`` as indented JSON to ``out`` atomically (parent folders created) and say
    so; ``default`` as for ``json.dumps``. Returns the path."""
    path = write_text(out, json.dumps(result, indent=indent, default=default))
    print(f"\nwritten {path}")
    return path
