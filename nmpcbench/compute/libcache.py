"""The on-disk cache of compiled libraries: keys, one build per key, a quick first build.

A library's key is a hash of the generated C source, the compiler, its flags and the CasADi
version -- nothing of the Python code that built the Function, so an edit that leaves the
generated source alone (a docstring, another controller, a study file) keeps every library.

**One build per key, across processes.** A build holds an exclusive lock (``flock``) on a file
named after its key (``locks/``): of several workers that need the same library one compiles,
the others wait and then load its result. Libraries appear atomically (compiled into a
temporary file, then renamed), so a reader never sees a partial one.

**A quick first build, the optimized one later** (``NMPCBENCH_FINAL_BUILD``). A first run on a
new machine would spend most of its time in ``gcc -O2/-O3`` (CACC's fused loops are ~100 kB of C
each). Where the optimized library is missing, the build is first done at ``-Og``
(:func:`first_flags`; on the quick study's 17 generated sources 3.5x less gcc CPU time than
``-O2`` and 1.6x less than ``-O1``, the code 14 % slower than ``-O2``'s and 7 % slower than
``-O1``'s in the geometric mean; slowest, CACC's fused loops 13-35 % and MPPI's and PF-MPC's
10-step rollouts 33-71 % slower than at ``-O1``, ``benchmarks/bench_quick_build.py``; the quick
study's first run then takes 1.45x the CPU time of the warm one, against 1.50x with ``-O1``,
``benchmarks/bench_cold_start.py``) and the optimized library is compiled by a detached,
low-priority (``nice 19``) process (``compute/_final_build.py``) that outlives the run; the next
Function of that key loads it (on a loaded machine the background builds wait for idle cores, so
the optimized library may come a few runs later). ``"background"`` (default) does this,
``"now"`` builds the optimized library at once (the first run waits for it), ``"never"`` keeps
the ``-Og`` build (the tests: no process outlives them). A run's numbers do not depend on which
of the two builds it loaded: the two differ only in the optimization level, which gcc applies
without changing any floating-point operation (no ``-ffast-math``, no reassociation), and
``-ffp-contract=off`` in both keeps gcc from fusing a multiply and an add into one FMA
instruction where the target has one (aarch64; x86-64 without ``-march`` has none, so the flag
changes no result there). That is why the records' evaluation path
(:mod:`nmpcbench.study.provenance`) need not say which build ran, and why flags given in
``NMPCBENCH_CFLAGS`` (which may change the arithmetic, e.g. ``-mfma``) are always built as
given, at once. """

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from nmpcbench.core.errors import ConfigError

try:  # POSIX; elsewhere concurrent builders of one key both compile (the rename stays atomic)
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

FINAL_BUILDS = ("background", "now", "never")
#: a scheduled optimized build older than this is taken as lost (its process was killed)
PENDING_STALE_S = 3600.0
#: the optimization level of the quick first build (module docstring)
QUICK_LEVEL = "-Og"
_OPTIMIZED = ("-O2", "-O3", "-Os")


def first_flags(flags: tuple[str, ...]) -> tuple[str, ...]:
    """The flags of the quick first build: ``flags`` with ``-O2``/``-O3``/``-Os`` replaced by
    :data:`QUICK_LEVEL` (``flags`` itself when they optimize less already: ``-O1`` too, which
    is built once, as asked; NMPC's NLP libraries ask for it)."""
    return tuple(QUICK_LEVEL if f in _OPTIMIZED else f for f in flags)


def final_build_mode() -> str:
    """``NMPCBENCH_FINAL_BUILD`` (see module docstring), ``"background"`` when unset."""
    mode = os.environ.get("NMPCBENCH_FINAL_BUILD") or "background"
    if mode not in FINAL_BUILDS:
        raise ConfigError(f"NMPCBENCH_FINAL_BUILD={mode!r} is unknown; use one of "
                          f"{FINAL_BUILDS}")
    return mode


def library_path(root: Path, name: str, source: bytes, compiler: str,
                 flags: tuple[str, ...], version: str) -> Path:
    """Where the library of ``source`` built by ``compiler`` with ``flags`` is cached."""
    key = hashlib.sha256(source + " ".join((compiler, *flags, version)).encode())
    return root / f"{name}_{key.hexdigest()[:20]}.so"


@contextlib.contextmanager
def build_lock(lib: Path) -> Iterator[None]:
    """Hold the exclusive build lock of ``lib`` (blocks while another process or thread holds
    it)."""
    if fcntl is None:  # pragma: no cover - Windows
        yield
        return
    locks = lib.parent / "locks"
    locks.mkdir(exist_ok=True)
    with open(locks / (lib.stem + ".lock"), "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX)
        except OSError:  # a file system without locks: build unlocked (the rename is atomic)
            yield
            return
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def compile_into(compiler: str, flags: tuple[str, ...], src: Path, lib: Path) -> None:
    """Compile ``src`` to ``lib`` unless it exists; one process at a time per ``lib``."""
    with build_lock(lib):
        if lib.exists():
            return
        tmp = lib.with_name(f".{lib.name}.{os.getpid()}.tmp")
        try:
            subprocess.run([compiler, *flags, str(src), "-o", str(tmp)], check=True,
                           capture_output=True, timeout=600)
            os.replace(tmp, lib)  # atomic: readers never see a partial library
        finally:
            tmp.unlink(missing_ok=True)


def pending_path(lib: Path) -> Path:
    """The source kept for ``lib``'s scheduled background build (removed when it is done)."""
    return lib.parent / "pending" / (lib.stem + ".c")


def schedule_final(compiler: str, flags: tuple[str, ...], source: bytes, lib: Path) -> bool:
    """Start the detached, low-priority build of ``lib`` from ``source`` unless one is under
    way; True when this call started it."""
    pending = pending_path(lib)
    pending.parent.mkdir(exist_ok=True)
    try:
        fd = os.open(pending, os.O_WRONLY | os.O_CREAT | os.O_EXCL)
    except FileExistsError:
        try:
            if time.time() - pending.stat().st_mtime < PENDING_STALE_S:
                return False
        except FileNotFoundError:  # finished meanwhile
            return False
        fd = os.open(pending, os.O_WRONLY | os.O_TRUNC)
    with os.fdopen(fd, "wb") as fh:
        fh.write(source)
    script = Path(__file__).with_name("_final_build.py")
    # -S -P: the standard library only, nothing of the working directory. A process group of
    # its own (Ctrl-C on the run does not reach it; it outlives the run) but the same session:
    # where the kernel groups CPU time by session (autogroup), its nice 19 then ranks it below
    # the run that started it, which a session of its own would compete with as an equal.
    subprocess.Popen(
        [sys.executable, "-S", "-P", str(script), compiler, str(pending), str(lib), *flags],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        process_group=0, close_fds=True)
    return True


def pending_builds(root: Path) -> list[Path]:
    """The scheduled background builds in the cache ``root`` not finished yet."""
    return sorted((root / "pending").glob("*.c"))
