"""Defaults that do not suit a plant: one warning per cell whose controller runs with its
default parameters and saturates its input in more than half of its steps or fails in half of
its runs: a default chosen for other plants should say so, not fail silently. ``nmpcbench run``
prints them; they point to tuning.

- :func:`saturation`: per run, the steps with some input at (within 1e-9 of the input range of)
  a bound, and the steps run (up to a divergence), stored in the run's record as
  ``saturation = {"steps": k, "of": K}``.
- :func:`uses_defaults`: whether a cell's parameters leave every tunable parameter at its
  default: no keys other than :data:`NOT_TUNING` (those choose an implementation or an
  estimator, not a gain or weight), and a controller with parameters to tune at all (a
  baseline whose Config has no fields, like holding u0, has nothing to tune and is left out).
- :func:`default_warnings`: the warning lines of a study's records, one per (comparison,
  controller) cell that uses defaults and has ``failed >= runs / 2`` (any outcome but
  ``success``) or more than :data:`SATURATION_LIMIT` of its steps saturated.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from nmpcbench.core.errors import NmpcbenchError
from nmpcbench.plugins import registry

#: parameter keys that select an implementation or an estimator: a cell with only these uses
#: the controller's default tuning
NOT_TUNING = frozenset({"variant", "estimator", "estimator_params", "eval_path", "inner_loop",
                        "stats"})
#: a cell warns above this fraction of steps with an input at a bound ...
SATURATION_LIMIT = 0.5
#: ... or at this fraction of failed runs and more
FAILURE_LIMIT = 0.5


def saturation(u: np.ndarray, u_min: np.ndarray, u_max: np.ndarray,
               steps: int | None = None) -> dict[str, int]:
    """``{"steps": k, "of": K}``: of the first ``steps`` rows of the inputs ``u`` (K, s) (all
    when None), the K' = k rows with some input within 1e-9 of the range of ``u_min`` or
    ``u_max`` (input units)."""
    u = np.atleast_2d(np.asarray(u, dtype=float))[: steps]
    lo, hi = np.asarray(u_min, dtype=float), np.asarray(u_max, dtype=float)
    tol = 1e-9 * np.maximum(hi - lo, 1e-300)
    at = np.any((u <= lo + tol) | (u >= hi - tol), axis=1) if u.size else np.zeros(0, bool)
    return {"steps": int(np.count_nonzero(at)), "of": int(at.size)}


def _tunable(name: str) -> bool:
    try:
        cls = registry.controller_class(name)
    except NmpcbenchError:
        return True  # unknown here (a plugin not imported): judge by its records
    config = getattr(cls, "Config", None)
    return config is None or not dataclasses.is_dataclass(config) or bool(
        dataclasses.fields(config))


def uses_defaults(controller_name: str, params: dict[str, Any]) -> bool:
    """The cell's parameters leave every tunable parameter at its default (module
    docstring)."""
    return set(params) <= NOT_TUNING and _tunable(controller_name)


def cell_warning(records: Sequence[dict[str, Any]]) -> str | None:
    """The warning line for one cell's records (same comparison and controller), or None."""
    if not records:
        return None
    first = records[0]
    if not uses_defaults(str(first.get("controller_name", "")), dict(first.get("params", {}))):
        return None
    runs = len(records)
    failed = sum(r.get("outcome") != "success" for r in records)
    sat = [r["saturation"] for r in records if isinstance(r.get("saturation"), dict)]
    of = sum(int(s["of"]) for s in sat)
    fraction = sum(int(s["steps"]) for s in sat) / of if of else 0.0
    if not (failed >= FAILURE_LIMIT * runs or fraction > SATURATION_LIMIT):
        return None
    return (f"warning: {first.get('controller')} on {first.get('variant')} runs with default "
            f"parameters and failed {failed} of {runs} runs, input saturated in "
            f"{100 * fraction:.0f} % of the steps: its defaults do not suit this plant; tune it "
            "(tune = \"default\" in its [[controller]] table) or set its parameters")


def default_warnings(records: Iterable[dict[str, Any]]) -> list[str]:
    """One warning line per cell of ``records`` that :func:`cell_warning` flags, in the order
    the cells first appear."""
    cells: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for rec in records:
        cells.setdefault((str(rec.get("variant")), str(rec.get("controller"))), []).append(rec)
    return [w for recs in cells.values() if (w := cell_warning(recs)) is not None]
