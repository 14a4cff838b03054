"""The detached background build of an optimized library (:mod:`nmpcbench.compute.libcache`).

Run as ``python -S -P _final_build.py COMPILER SOURCE LIBRARY FLAGS...`` by
:func:`nmpcbench.compute.libcache.schedule_final`, in a process group of its own so that it
outlives the run that started it. Standard library only (it imports nothing of nmpcbench, nor
CasADi): at the lowest priority, under the library's build lock, compile ``SOURCE`` into a
temporary file, rename it to ``LIBRARY``, then remove ``SOURCE`` (the mark that the build is
pending).
"""

import os
import subprocess
import sys
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


def main(compiler: str, source: str, library: str, *flags: str) -> int:
    src, lib = Path(source), Path(library)
    if hasattr(os, "nice"):  # POSIX
        os.nice(19)
    try:
        locks = lib.parent / "locks"
        locks.mkdir(exist_ok=True)
        with open(locks / (lib.stem + ".lock"), "a") as fh:
            if fcntl is not None:
                fcntl.flock(fh, fcntl.LOCK_EX)
            if lib.exists():
                return 0
            tmp = lib.with_name(f".{lib.name}.{os.getpid()}.tmp")
            try:
                subprocess.run([compiler, *flags, str(src), "-o", str(tmp)], check=True,
                               capture_output=True, timeout=3600)
                os.replace(tmp, lib)
            finally:
                tmp.unlink(missing_ok=True)
        return 0
    except (OSError, subprocess.SubprocessError):
        return 1  # the quick build stays in use; the next run schedules this build again
    finally:
        src.unlink(missing_ok=True)


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
