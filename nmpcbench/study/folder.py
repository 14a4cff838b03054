"""Guards of a results folder (``--out``): one writer at a time, one study per folder, damaged
records named.

- **Lock.** :func:`locked` holds ``DIR/.nmpcbench.lock`` (an exclusive ``flock`` on it; the
  file names the holder's PID) while a study runs. A second run into the same folder is refused,
  naming that PID. The kernel drops the lock of a process that dies, so a lock file left by a
  dead process is taken over without asking. Nested use in one process is allowed (the command
  line holds it around the run and the tables; :func:`nmpcbench.study.runner.run_study` takes
  it again inside).
- **Owner.** :func:`claim` refuses a folder whose ``study.json`` names another study; the same
  study (same name) resumes. ``--overwrite`` removes the old results first (:func:`discard`,
  only the entries of :data:`OUTPUTS`).
- **Records.** :func:`scan` reads every record JSON under ``DIR/runs`` once, validated by
  :func:`nmpcbench.study.records.check_record`: the good ones by key, the damaged ones with
  their problem.

Every refusal is a :class:`~nmpcbench.core.errors.ConfigError` naming the folder and the way on;
an operating-system error (``--out`` is a file, a read-only folder) becomes one too.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.study.records import check_record

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Linux or macOS: no lock
    fcntl = None  # type: ignore[assignment]

LOCK_NAME = ".nmpcbench.lock"
#: what a results folder holds besides the lock: removed by ``--overwrite`` (nothing else is)
OUTPUTS = ("runs", "figures", "study.json", "study.toml", "summary.json", "index.html",
           "table.md", "table.tex", "table.csv")


def _os_error(out: Path, doing: str, exc: OSError) -> ConfigError:
    return ConfigError(f"{out}: cannot {doing} ({exc.strerror or exc}); give --out a folder "
                       "you can write to")


def _holder(path: Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


@contextmanager
def locked(out: str | Path) -> Iterator[Path]:
    """Hold the lock of results folder ``out`` (created if missing) for the ``with`` block.

    Raises ConfigError if another live process holds it, or if ``out`` cannot be created or
    written (a file, a read-only folder)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"{out}: is a file, not a folder; give --out a folder") from None
    except OSError as exc:
        raise _os_error(out, "create the results folder", exc) from None
    path = out / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except NotADirectoryError:
        raise ConfigError(f"{out}: is a file, not a folder; give --out a folder") from None
    except OSError as exc:
        raise _os_error(out, f"write the lock file {LOCK_NAME}", exc) from None
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pid = _holder(path)
                if pid == os.getpid():  # this process holds it already (nested use)
                    yield out
                    return
                raise ConfigError(
                    f"{out}: another nmpcbench run (PID {pid if pid is not None else '?'}) is "
                    f"writing this results folder (lock {path}); wait for it to end, or give "
                    "another --out") from None
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
        except OSError as exc:
            raise _os_error(out, f"write the lock file {LOCK_NAME}", exc) from None
        try:
            yield out
        finally:
            try:
                os.ftruncate(fd, 0)  # kept (not unlinked): unlinking would race a new holder
            except OSError:
                pass
    finally:
        os.close(fd)


def _clear(out: Path) -> None:
    for name in OUTPUTS:
        p = out / name
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            elif p.exists() or p.is_symlink():
                p.unlink()
        except OSError as exc:
            raise _os_error(out, f"remove the old {name}", exc) from None


def owner(out: Path) -> str | None:
    """The name of the study whose results ``out`` holds (None: no ``study.json``)."""
    path = out / "study.json"
    if not path.exists():
        return None
    try:
        name = json.loads(path.read_text()).get("name")
    except (OSError, ValueError, AttributeError):
        raise ConfigError(f"{path}: damaged (not the JSON copy of a study); give another "
                          "--out, or --overwrite to replace this folder's results") from None
    return str(name)


def claim(out: Path, study_name: str) -> None:
    """Refuse ``out`` for study ``study_name`` if it holds another study's results (the fix
    named: another folder, or ``--overwrite``, :func:`discard`)."""
    old = owner(out)
    if old is not None and old != study_name:
        raise ConfigError(f"{out}: holds the results of study {old!r}, not {study_name!r}; "
                          "give another --out, or --overwrite to replace them")


def discard(out: Path) -> None:
    """Remove the results in ``out`` (what ``--overwrite`` replaces)."""
    _clear(out)


@dataclass(frozen=True)
class Scan:
    """The records found in a results folder: good ones by key, damaged ones with why."""

    records: dict[str, dict[str, Any]]
    damaged: tuple[tuple[Path, str], ...]


def scan(out: Path) -> Scan:
    """Every record JSON below ``out/runs``, validated (temporary files are skipped)."""
    good: dict[str, dict[str, Any]] = {}
    bad: list[tuple[Path, str]] = []
    root = Path(out) / "runs"
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for name in sorted(filenames):
            if name.startswith(".") or not name.endswith(".json"):
                continue
            path = Path(dirpath) / name
            rec, problem = check_record(path)
            place = path.relative_to(root).with_suffix("").as_posix()
            if rec is not None and rec["key"] != place:
                problem = f"its key {rec['key']!r} is not its place {place!r}"
                rec = None
            if rec is None:
                bad.append((path, problem))
            else:
                good[place] = rec
    return Scan(good, tuple(bad))


def damaged_error(out: Path, damaged: tuple[tuple[Path, str], ...], what: str) -> ConfigError:
    """The refusal of a folder with damaged records: the first one named, the fix given."""
    path, problem = damaged[0]
    more = f" (and {len(damaged) - 1} more)" if len(damaged) > 1 else ""
    return ConfigError(f"{path}: damaged run record ({problem}){more}; {what}")
