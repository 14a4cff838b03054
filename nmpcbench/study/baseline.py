"""CI regression of a study's results against a recorded baseline (``nmpcbench check``).

A baseline (TOML, recorded by ``nmpcbench baseline``, :mod:`.baseline_record`) holds one
``[[check]]`` row per cell (comparison x controller) and statistic, each with the accepted band
``lo <= value <= hi`` in the statistic's own units. Row kinds:

- ``recorded``: the number of runs found must equal the number the study expects (a missing
  run fails);
- ``outcome`` (quantity = the outcome: ``success``, ``diverged``, ``error``, a plant failure
  mode such as ``quench``, ``off_target``) and ``finite`` (runs whose numbers count): counts;
  an outcome the baseline never saw in a cell fails as soon as one run has it;
- ``mean`` and ``median`` (quantity = ``ISE``, ``IAE``, ``ITSE``, ``ITAE``, ``rmse_<state>``,
  ``effort``, ``smoothness``): statistics of the finite runs. A NaN row is an explicit match:
  it passes only if the statistic is NaN here too; a number against NaN fails either way.

How each band was obtained is in the baseline file's header and in each row's ``basis``.

A baseline of format 2 also holds every recorded run (``[[run]]``: comparison, controller,
seed, outcome and ``values``, its per-run quantities), the evaluation path that made them
(``[path]``), the exact tier's relative tolerance (``exact_tolerance``), the paired tests'
per-test level (``alpha``) and per cell the smallest shift of the median ISE they detect
(``[[cell]]``); :func:`select_tier` and :mod:`.baseline_runs` use them. A baseline without runs
(format 1) is checked by its bands alone.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.study.baseline_runs import Failure, RunValue, path_difference
from nmpcbench.study.summary import Cell, Summary

KINDS = ("recorded", "outcome", "finite", "mean", "median")
STUDY_KEYS = ("study", "runs", "seed", "convention")


@dataclass(frozen=True)
class Row:
    """One checked statistic of one cell and its accepted band ``[lo, hi]``."""

    comparison: str
    controller: str
    kind: str
    quantity: str
    value: float
    lo: float
    hi: float
    basis: str = ""

    @property
    def name(self) -> str:
        return f"{self.kind} {self.quantity}".strip()

    def accepts(self, v: float) -> bool:
        if math.isnan(self.value):
            return math.isnan(v)
        return math.isfinite(v) and self.lo <= v <= self.hi


@dataclass(frozen=True)
class Baseline:
    """A loaded baseline: the study it belongs to and its rows."""

    study: str
    runs: int
    seed: int
    convention: str
    rows: tuple[Row, ...]
    format: int = 1
    path: dict[str, str] = field(default_factory=dict)  # the recorded runs' evaluation path
    runs_recorded: tuple[RunValue, ...] = ()
    exact_tolerance: float = math.nan  # relative
    alpha: float = math.nan  # per paired test
    detects: dict[tuple[str, str], str] = field(default_factory=dict)  # cell -> what it detects

    def cells(self) -> list[tuple[str, str]]:
        return list(dict.fromkeys((r.comparison, r.controller) for r in self.rows))


def load(path: str | Path) -> Baseline:
    """Read a baseline file; errors name the file and the fix."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the baseline ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    fix = "record it again with `nmpcbench baseline STUDY.toml --out FILE`"
    for key in (*STUDY_KEYS, "check"):
        if key not in data:
            raise ConfigError(f"{path}: missing key {key!r}; {fix}")
    rows = []
    for i, c in enumerate(data["check"]):
        try:
            row = Row(str(c["comparison"]), str(c["controller"]), str(c["kind"]),
                      str(c.get("quantity", "")), float(c["value"]), float(c["lo"]),
                      float(c["hi"]), str(c.get("basis", "")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{path}: check[{i}] is malformed ({exc!r}); {fix}") from None
        if row.kind not in KINDS:
            raise ConfigError(f"{path}: check[{i}].kind {row.kind!r} is not one of {KINDS}; "
                              f"{fix}")
        rows.append(row)
    base = Baseline(str(data["study"]), int(data["runs"]), int(data["seed"]),
                    str(data["convention"]), tuple(rows))
    if "run" not in data:
        return base
    try:
        runs = tuple(RunValue(str(r["comparison"]), str(r["controller"]), int(r["seed"]),
                              str(r["outcome"]), {str(k): float(v) for k, v in
                                                  r["values"].items()}) for r in data["run"])
        detects = {(str(c["comparison"]), str(c["controller"])): str(c["detects"])
                   for c in data.get("cell", [])}
        return Baseline(base.study, base.runs, base.seed, base.convention, base.rows,
                        int(data["format"]), {str(k): str(v) for k, v in data["path"].items()},
                        runs, float(data["exact_tolerance"]), float(data["alpha"]), detects)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{path}: its runs, path or tolerances are malformed ({exc!r}); "
                          f"{fix}") from None


def select_tier(here: dict[str, str], baseline: Baseline) -> tuple[str, str]:
    """``("exact" | "statistical" | "bands", why)``: exact when the results' evaluation path
    ``here`` is the baseline's, statistical on another path, bands for a baseline without
    runs."""
    if not baseline.runs_recorded:
        return "bands", "the baseline records no runs (format 1): bands only; re-record it " \
            "with `nmpcbench baseline` for the exact and paired tiers"
    diff = path_difference(here, baseline.path)
    if diff:
        return "statistical", "the evaluation path differs: " + "; ".join(diff)
    return "exact", "the results were made on the baseline's evaluation path (" + ", ".join(
        f"{k} {v}" for k, v in baseline.path.items()) + ")"


def observed(cell: Cell, kind: str, quantity: str) -> float:
    """The value of a row's statistic in ``cell``."""
    if kind == "recorded":
        return float(cell.recorded)
    if kind == "finite":
        return float(cell.finite)
    if kind == "outcome":
        return float(cell.outcomes.get(quantity, 0))
    if kind in ("mean", "median"):
        try:
            return float(getattr(cell.stat(quantity), kind))
        except KeyError:
            return math.nan
    raise ValueError(kind)


def _fmt(x: float) -> str:
    return f"{x:.6g}" if not float(x).is_integer() or abs(x) >= 1e6 else f"{int(x)}"


def _message(row: Row, v: float) -> str:
    if math.isnan(row.value):
        return f"{_fmt(v)} here, NaN in the baseline (the statistic was undefined)"
    if not math.isfinite(v):
        return f"NaN here (undefined: no finite run?), baseline {_fmt(row.value)}"
    rel = f", {(v - row.value) / abs(row.value):+.3g} relative" if row.value else ""
    basis = f"; band: {row.basis}" if row.basis else ""
    return f"{_fmt(v)} outside [{_fmt(row.lo)}, {_fmt(row.hi)}] (baseline {_fmt(row.value)}" \
           f"{rel}){basis}"


def check(summary: Summary, baseline: Baseline) -> tuple[list[Failure], int, list[str]]:
    """Failures of ``summary`` against ``baseline``, the number of checks made, and notes
    (cells of the results the baseline does not cover)."""
    fails = [Failure("study", "-", key, f"{getattr(summary, key)!r} here but "
                     f"{getattr(baseline, key)!r} in the baseline: run the same study")
             for key in STUDY_KEYS if getattr(summary, key) != getattr(baseline, key)]
    if fails:
        return fails, 0, []
    cells = {(comp.label, c.controller): c for comp in summary.comparisons for c in comp.cells}
    n = 0
    for comp, ctrl in baseline.cells():
        if (comp, ctrl) not in cells:
            n += 1
            fails.append(Failure(comp, ctrl, "cell", "missing from the results (was the "
                                 "comparison or controller renamed or removed?)"))
    seen_outcomes: dict[tuple[str, str], set[str]] = {}
    for row in baseline.rows:
        cell = cells.get((row.comparison, row.controller))
        if cell is None:
            continue
        if row.kind == "outcome":
            seen_outcomes.setdefault((row.comparison, row.controller), set()).add(row.quantity)
        n += 1
        v = observed(cell, row.kind, row.quantity)
        if not row.accepts(v):
            fails.append(Failure(row.comparison, row.controller, row.name, _message(row, v)))
    for key, known in seen_outcomes.items():
        for outcome, count in cells[key].outcomes.items():
            if outcome not in known and count:
                n += 1
                fails.append(Failure(*key, f"outcome {outcome}", f"{count} runs, an outcome "
                                     "the baseline never saw in this cell"))
    notes = [f"{comp} / {ctrl}: not in the baseline (not checked)" for comp, ctrl in cells
             if (comp, ctrl) not in set(baseline.cells())]
    return fails, n, notes


def toml_value(v: Any) -> str:
    """A TOML literal of ``v`` (floats exact, NaN as ``nan``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) \
            else repr(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return str(v)
