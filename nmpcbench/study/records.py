"""Run records on disk: one JSON (metrics, outcome, metadata) and one NPZ (trajectories) per run.

Layout of a results folder::

    DIR/study.json                                   the validated study (self-contained)
    DIR/runs/<variant>/<controller>/seed_000007.npz  t, x, x_hat, y, u, r, step_time, and
                                                     violation (K+1, n_constraints) with
                                                     constraints, d_u (K, s) and d_x (K, n)
                                                     with disturbances
    DIR/runs/<variant>/<controller>/seed_000007.json the record (with its plant's typed
                                                     description, "plant"); written last

Both files are written to a temporary name and renamed into place (``os.replace``), the NPZ
first: a JSON record exists only once its run is complete, so an interrupted study resumes
from the JSON files it finds and never reads half a record.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.plant_info import PlantInfo
from nmpcbench.core.simulate import RunResult

ARRAYS = ("t", "x", "x_hat", "y", "u", "r", "step_time")
#: arrays a record holds only where the run has them (constraints, disturbances)
OPTIONAL_ARRAYS = ("violation", "d_u", "d_x")
FORMAT = 1
#: keys every record holds (a record without one is damaged)
REQUIRED = ("format", "key", "spec_hash", "variant", "controller", "seed", "index", "status",
            "outcome", "metrics", "provenance")


def _atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def record_paths(out: Path, key: str) -> tuple[Path, Path]:
    """(JSON, NPZ) paths of the record ``key`` (``variant/controller/seed_N``) under ``out``."""
    base = Path(out) / "runs" / key
    return base.with_suffix(".json"), base.with_suffix(".npz")


def write_record(out: Path, record: dict[str, Any], arrays: dict[str, np.ndarray] | None) -> Path:
    """Write one run's record atomically (trajectories first, the JSON last)."""
    js, npz = record_paths(out, record["key"])
    if arrays is not None:
        named: dict[str, Any] = dict(arrays)
        # uncompressed: zlib took 0.2 ms more per record (in the process that collects the
        # runs, beside the workers) for 25 % fewer bytes
        _atomic_write(npz, lambda fh: np.savez(fh, **named))
        record = {**record, "trajectories": npz.name}
    text = json.dumps(record, indent=1, sort_keys=True).encode()
    _atomic_write(js, lambda fh: fh.write(text))
    return js


def read_record(path: Path) -> dict[str, Any] | None:
    """The record at ``path``, or None if it is missing or damaged (:func:`check_record`)."""
    return check_record(path)[0]


def check_record(path: Path) -> tuple[dict[str, Any] | None, str]:
    """``(record, "")``, or ``(None, problem)`` for a record that is missing or damaged: its
    JSON does not parse (truncated, emptied), a required key (:data:`REQUIRED`) is missing, it
    is of another format, or the trajectories it names are missing or not an NPZ archive."""
    path = Path(path)
    try:
        rec = json.loads(path.read_text())
    except FileNotFoundError:
        return None, "missing"
    except OSError as exc:
        return None, f"cannot be read ({exc.strerror})"
    except ValueError as exc:
        return None, f"not valid JSON, truncated or emptied? ({exc})"
    if not isinstance(rec, dict):
        return None, "not a JSON object"
    missing = [k for k in REQUIRED if k not in rec]
    if missing:
        return None, f"missing keys {missing}"
    if rec["format"] != FORMAT:
        return None, f"format {rec['format']!r}, this version reads {FORMAT}"
    traj = rec.get("trajectories")
    if traj:
        npz = path.with_name(str(traj))
        if not npz.is_file():
            return None, f"its trajectories {npz.name} are missing"
        if not zipfile.is_zipfile(npz):
            return None, f"its trajectories {npz.name} are not an NPZ archive"
    return rec, ""


def read_arrays(npz: Path) -> dict[str, Any]:
    """The arrays of a run's NPZ: :data:`ARRAYS` and those of :data:`OPTIONAL_ARRAYS` it
    holds."""
    with np.load(npz) as data:
        arr = {k: data[k] for k in ARRAYS}
        arr.update({k: data[k] for k in OPTIONAL_ARRAYS if k in data.files})
    return arr


def load_run(out: Path, record: dict[str, Any], plant: PlantInfo | None = None) -> RunResult:
    """The trajectories of a record as a :class:`RunResult` (the one reader of a run's NPZ).

    ``plant``: the run's plant description; default the one the record carries (a record
    written before records carried it needs it given:
    :func:`nmpcbench.study.plants.record_plant`)."""
    if plant is None:
        if record.get("plant") is None:
            raise ConfigError(f"run {record['key']}: the record carries no plant description; "
                              "pass plant=nmpcbench.study.plants.record_plant(study, record)")
        plant = PlantInfo.from_json(record["plant"])
    _, npz = record_paths(out, record["key"])
    return RunResult(**read_arrays(npz), status=record["status"],
                     diverged_at=record.get("diverged_at"),
                     n_clipped=int(record["metrics"].get("n_clipped", 0)), info=(),
                     plant=plant, meta=record.get("meta", {}),
                     message=record.get("message", ""))


def run_arrays(run: RunResult) -> dict[str, np.ndarray]:
    out = {k: np.asarray(getattr(run, k)) for k in ARRAYS}
    for k in OPTIONAL_ARRAYS:
        v = getattr(run, k)
        if v is not None and np.size(v):
            out[k] = np.asarray(v)
    return out
