"""Low-overhead evaluation of CasADi Functions: gcc-compiled libraries (cached) and buffers.

Calling a CasADi Function from Python costs tens of microseconds, almost all of it argument
conversion; for the small batched functions of sampling controllers that is most of the work.
Two remedies, used together by :class:`Buffered`:

- ``Function.buffer()`` (:class:`nmpcbench.core.buffers.BufferedFunction`): the Function reads
  its inputs from, and writes its outputs to, preallocated numpy arrays; a call is then one C++
  dispatch (~4x cheaper).
- :func:`compile_function`: ``Function.generate`` to C, ``gcc -O2 -shared``, load the library
  with ``casadi.external`` (another ~4x). Libraries are cached on disk, keyed by a hash of the
  generated source and the compiler flags, so each distinct Function is compiled once per
  machine, by one process at a time; where the optimized library is missing, a quick ``-Og``
  build serves first and the optimized one is compiled in the background
  (:mod:`nmpcbench.compute.libcache`, which says why the numbers are the same). Cache
  directory: ``$NMPCBENCH_CACHE_DIR``, else ``$XDG_CACHE_HOME/nmpcbench/casadi``, else
  ``~/.cache/nmpcbench/casadi``.

Evaluation paths (``path`` arguments): ``"compiled"`` (raise if no compiler works),
``"interpreted"`` (CasADi's virtual machine), ``"auto"`` (compiled when a C compiler is found
and the build succeeds, interpreted otherwise). The path actually used is recorded
(:attr:`CompiledFunction.path`), because the two may differ in the last bits of floating-point
results (the compiler may reorder or fuse operations): a run is bit-reproducible for one
machine and path, not across paths.

Code generation writes into a temporary directory named by its absolute path (a
``CodeGenerator`` with a directory prefix), never into, or by changing, the working directory:
several threads of one process may build at once.

Environment overrides (to measure how results move with the evaluation path, e.g. for
``nmpcbench baseline``): ``NMPCBENCH_EVAL_PATH`` (``auto``, ``compiled`` or ``interpreted``)
replaces the path wherever a caller asks for ``"auto"`` (an explicit path is kept), and
``NMPCBENCH_CFLAGS`` (e.g. ``"-O0"`` or ``"-O3 -march=native"``) replaces the optimization
flags of :data:`DEFAULT_FLAGS` (``-fPIC -shared`` are always added) and is built as given, with
no quick first build. Unset: the defaults. ``NMPCBENCH_FINAL_BUILD`` (``background``, ``now``,
``never``) says when the optimized build is made (:mod:`nmpcbench.compute.libcache`).

Memory layout: CasADi stores matrices column-major, numpy C-order arrays row-major, so a CasADi
``(rows, cols)`` input is a numpy ``(cols, rows)`` array -- batch first, one sample per row.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import tempfile
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import casadi as ca

from nmpcbench.compute import libcache
from nmpcbench.core import checking
from nmpcbench.core.buffers import BufferedFunction, densified
from nmpcbench.core.errors import ConfigError

#: the evaluation paths (module docstring): annotate a Config field with it
EvalPath = Literal["auto", "compiled", "interpreted"]
PATHS: tuple[str, ...] = typing.get_args(EvalPath)
DEFAULT_FLAGS = ("-O2", "-ffp-contract=off", "-fPIC", "-shared")


@dataclass(frozen=True, eq=False)
class CompiledFunction:
    """A Function ready to evaluate and how it was obtained.

    Attributes:
        fn: the Function to call (an ``external`` or the original).
        path: ``"compiled"`` or ``"interpreted"``.
        reason: why the interpreted path was taken (empty when compiled).
        library: path of the shared library (compiled path only).
    """

    fn: ca.Function
    path: str
    reason: str = ""
    library: str = ""


def cache_dir() -> Path:
    """Where compiled libraries are kept (see module docstring)."""
    env = os.environ.get("NMPCBENCH_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "nmpcbench" / "casadi"


def find_compiler() -> str | None:
    """``$CC`` if set, else the first of gcc, cc, clang on the PATH, else None."""
    for name in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def compile_function(
    fn: ca.Function, path: str = "auto", flags: tuple[str, ...] = DEFAULT_FLAGS
) -> CompiledFunction:
    """``fn`` compiled to a cached shared library, or ``fn`` itself (see module docstring).

    Args:
        fn: any CasADi Function that supports code generation.
        path: ``"auto"``, ``"compiled"`` or ``"interpreted"``.
        flags: compiler flags (must produce a shared library).
    """
    lib = compile_library(fn.name(), [fn], path, flags)
    if lib.path == "interpreted":
        return CompiledFunction(fn, "interpreted", lib.reason)
    try:
        return CompiledFunction(ca.external(fn.name(), lib.library), "compiled", "", lib.library)
    except RuntimeError as exc:  # a library that does not load
        if path == "compiled":
            raise ConfigError(f"loading CasADi Function {fn.name()!r} failed: {exc}") from exc
        return CompiledFunction(fn, "interpreted", f"compilation failed: {exc}")


def compile_library(
    name: str, fns: list[ca.Function], path: str = "auto",
    flags: tuple[str, ...] = DEFAULT_FLAGS,
) -> CompiledFunction:
    """The Functions ``fns`` compiled into one cached shared library named after ``name``
    (the same cache, key and paths as :func:`compile_function`). The result's ``library``
    is the library's path (empty on the interpreted path, whose ``reason`` says why) and its
    ``fn`` the first Function, uncompiled: a caller loads what it needs from the library
    (``casadi.external``, or ``nlpsol`` given the library, which finds the solver's
    functions in it by name)."""
    first = fns[0]
    if path == "auto" and checking.active():  # construction that is only a check
        path = "interpreted"
    if path == "auto":
        path = os.environ.get("NMPCBENCH_EVAL_PATH") or "auto"
        if path not in PATHS:
            raise ConfigError(f"NMPCBENCH_EVAL_PATH={path!r} is unknown; use one of {PATHS}")
    if path not in PATHS:
        raise ConfigError(f"evaluation path {path!r} is unknown; use one of {PATHS}")
    exact = bool(os.environ.get("NMPCBENCH_CFLAGS"))  # built as given, no quick first build
    if exact:  # replaces every caller's optimization flags
        flags = (*shlex.split(os.environ["NMPCBENCH_CFLAGS"]), "-fPIC", "-shared")
    if path == "interpreted":
        return CompiledFunction(first, "interpreted", "requested")
    compiler = find_compiler()
    if compiler is None:
        if path == "compiled":
            raise ConfigError(
                "evaluation path 'compiled' needs a C compiler (gcc, cc or clang on the PATH, or "
                "$CC); install one or use path 'auto' / 'interpreted'"
            )
        return CompiledFunction(first, "interpreted", "no C compiler found")
    try:
        lib = _build_library(name, fns, compiler, tuple(flags), exact)
        return CompiledFunction(first, "compiled", "", str(lib))
    except (OSError, RuntimeError, subprocess.CalledProcessError) as exc:
        if path == "compiled":
            raise ConfigError(f"compiling CasADi Function {name!r} failed: {exc}") from exc
        return CompiledFunction(first, "interpreted", f"compilation failed: {exc}")


def _build_library(name: str, fns: list[ca.Function], compiler: str,
                   flags: tuple[str, ...], exact: bool) -> Path:
    """Generate C for ``fns`` and return a cached library of it, compiling one if needed:
    ``flags`` as given when ``exact`` or in mode ``"now"``, else the quick first build where
    the optimized library is missing (:mod:`nmpcbench.compute.libcache`)."""
    root = cache_dir()
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=root) as tmp:
        # Function.generate writes into the working directory; a CodeGenerator given a
        # directory prefix writes the same source there (the process's cwd is left alone)
        gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for fn in fns:
            gen.add(fn)
        src = Path(gen.generate(str(Path(tmp).resolve()) + os.sep))
        text = src.read_bytes()
        version = getattr(ca, "__version__", "?")
        final = libcache.library_path(root, name, text, compiler, flags, version)
        mode = libcache.final_build_mode()
        quick = libcache.first_flags(flags)
        if final.exists() or exact or mode == "now" or quick == flags:
            libcache.compile_into(compiler, flags, src, final)
            return final
        first = libcache.library_path(root, name, text, compiler, quick, version)
        libcache.compile_into(compiler, quick, src, first)
        if mode == "background":
            libcache.schedule_final(compiler, flags, text, final)
        return first


class Buffered(BufferedFunction):
    """A Function, compiled where possible, bound to preallocated numpy arrays.

    The binding (``inputs``, ``outputs``, ``b()``, ``b.call(...)``, ``b.stats()``) is that of
    :class:`nmpcbench.core.buffers.BufferedFunction`; sparse inputs and outputs are densified
    first. ``path`` and ``reason`` say how the Function is evaluated (:func:`compile_function`).

    Args:
        fn: the Function to bind.
        path: evaluation path for :func:`compile_function` (``"interpreted"`` for Functions
            that cannot be code-generated, e.g. NLP solvers).
        flags: compiler flags (:data:`DEFAULT_FLAGS`; ``NMPCBENCH_CFLAGS`` replaces them).
    """

    def __init__(self, fn: ca.Function, path: str = "auto",
                 flags: tuple[str, ...] = DEFAULT_FLAGS) -> None:
        compiled = compile_function(densified(fn), path, flags)
        super().__init__(compiled.fn)
        self.path, self.reason = compiled.path, compiled.reason
