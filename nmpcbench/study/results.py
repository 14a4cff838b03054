"""A results folder as pandas DataFrames, for notebooks and scripts.

``nb.load_results(DIR)`` (and ``nb.run_study(...)``, which returns the same object) gives:

- ``runs``: one row per recorded run: variant, controller, controller name, seed, status,
  outcome, every criterion and metric of the record (NaN where a run has none: diverged and
  errored runs; constraint violations ``viol_*`` where the plant has constraints), the true
  parameter values of a run with model mismatch (``mismatch_<name>``), the step-time median,
  95th percentile and maximum (ms), the run's wall time (s), where it diverged, its message and
  the source hash of the code that made it;
- ``runs`` also holds the effort as a deviation from the steady-state input (``effort``), the
  absolute one (``effort_abs``) and the step-response quantities of each run (``settling_time``,
  ``overshoot_pct``, ``rise_time``: maxima over its set-point steps, NaN when a step never
  settled; ``steps``, ``unsettled_steps``; :mod:`nmpcbench.core.steps`);
- ``cells``: one row per (variant, controller): the summary's statistics (counts, success rate,
  mean, std, median and quartiles of every criterion and quantity, ``stepped`` and
  ``unsettled`` runs), exactly what the tables print;
- ``trajectories(variant, controller, seed)``: one run's time series indexed by time, with the
  true states, the controller's estimates, the measurements, the inputs and the set points,
  each column named with its unit (``"C [mol/l]"``, ``"C_hat [mol/l]"``, ``"qc [l/min]"``), and
  the disturbances of a run that has them (``"d_qc [l/min]"`` on an input, ``"d_T [K/min]"`` in
  a state's drift).

pandas is imported when this module is; the rest of the framework does not need it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import CRITERIA, quantities
from nmpcbench.study.config import Study
from nmpcbench.study.plants import record_plant
from nmpcbench.study.records import load_run
from nmpcbench.study.runner import StudyRun, load_records, load_study_dir
from nmpcbench.study.summary import Summary, summarize

_RUN_COLUMNS = ("variant", "controller", "controller_name", "seed", "index", "status",
                "outcome")


def _run_row(rec: dict[str, Any]) -> dict[str, Any]:
    row = {k: rec.get(k) for k in _RUN_COLUMNS}
    metrics = rec.get("metrics", {})
    for k, v in metrics.items():
        if k in ("status", "convention"):
            continue
        row[k] = np.nan if v is None else v
    for k, v in rec.get("mismatch", {}).items():
        row[f"mismatch_{k}"] = v
    row["wall_time_s"] = rec.get("wall_time_s", np.nan)
    row["diverged_at"] = rec.get("diverged_at")
    row["message"] = rec.get("message", "")
    row["source_hash"] = rec.get("provenance", {}).get("source_hash")
    return row


@dataclass(frozen=True, eq=False)
class Results:
    """The records, summary and trajectories of one results folder (see module docstring).

    Attributes:
        path: the results folder.
        study: the study that produced it.
        records: the raw run records (dicts, as written by the runner).
        summary: the statistics per comparison and controller (``summary.json``).
        execution: what :func:`run_study` did (None when loaded from disk).
    """

    path: Path
    study: Study
    records: tuple[dict[str, Any], ...]
    summary: Summary
    execution: StudyRun | None = None

    @property
    def runs(self) -> pd.DataFrame:
        """One row per run (see the module docstring), ordered by variant, controller, seed."""
        df = pd.DataFrame([_run_row(r) for r in self.records])
        first = [*_RUN_COLUMNS, *CRITERIA]
        rmse = sorted(c for c in df.columns if c.startswith("rmse_"))
        rest = [c for c in df.columns if c not in first and c not in rmse]
        df = df.reindex(columns=[c for c in first if c in df.columns] + rmse + rest)
        order = {(v.label, c): i for i, (v, c) in enumerate(
            (v, c) for v in self.study.variants for c in v.controllers)}
        df["_order"] = [order.get((v, c), len(order)) for v, c in zip(
            df["variant"], df["controller"], strict=True)]
        return df.sort_values(["_order", "seed"]).drop(columns="_order").reset_index(drop=True)

    @property
    def cells(self) -> pd.DataFrame:
        """One row per (variant, controller): the summary's statistics."""
        return pd.DataFrame(_cell_rows(self.summary))

    def trajectories(self, variant: str, controller: str, seed: int) -> pd.DataFrame:
        """One run's time series (index: time in the plant's unit); see the module docstring."""
        rec = next((r for r in self.records if (r["variant"], r["controller"], r["seed"]) ==
                    (variant, controller, seed)), None)
        if rec is None:
            have = sorted({(r["variant"], r["controller"]) for r in self.records})
            raise ConfigError(f"{self.path}: no run of variant {variant!r}, controller "
                              f"{controller!r}, seed {seed}; recorded cells are {have}")
        if not rec.get("trajectories"):
            raise ConfigError(f"{self.path}: run {rec['key']} has no trajectories (status "
                              f"{rec['status']}: {rec.get('message', '')})")
        plant = record_plant(self.study, rec)
        run = load_run(self.path, rec, plant)
        t, K = run.t, run.n_steps

        def padded(a: np.ndarray) -> np.ndarray:  # K-sample series, NaN at the final instant
            out = np.full((t.size, a.shape[1]), np.nan)
            out[:K] = a
            return out

        cols: dict[str, np.ndarray] = {}
        for i, s in enumerate(plant.states):
            cols[f"{s.name} [{s.unit}]"] = run.x[:, i]
        for i, s in enumerate(plant.states):
            cols[f"{s.name}_hat [{s.unit}]"] = padded(run.x_hat)[:, i]
        for i, s in enumerate(plant.outputs):
            cols[f"{s.name} [{s.unit}]" if s.name not in plant.state_names
                 else f"{s.name}_meas [{s.unit}]"] = padded(run.y)[:, i]
        for i, s in enumerate(plant.inputs):
            cols[f"{s.name} [{s.unit}]"] = padded(run.u)[:, i]
        for j, i in enumerate(plant.controlled):
            s = plant.states[i]
            cols[f"{s.name}_ref [{s.unit}]"] = run.r[:, j]
        if run.d_u is not None and run.d_x is not None:  # on the inputs, in the drift
            for i, s in enumerate(plant.inputs):
                cols[f"d_{s.name} [{s.unit}]"] = padded(run.d_u)[:, i]
            for i, s in enumerate(plant.states):
                cols[f"d_{s.name} [{s.unit}/{plant.time_unit}]"] = padded(run.d_x)[:, i]
        index = pd.Index(t, name=f"t [{plant.time_unit}]")
        return pd.DataFrame(cols, index=index)


def _cell_rows(summary: Summary) -> list[dict[str, Any]]:
    """Flat rows of the summary: one per (comparison, controller)."""
    rows = []
    for comp in summary.comparisons:
        for c in comp.cells:
            row: dict[str, Any] = {
                "variant": comp.label, "controller": c.controller, "controller_name": c.name,
                "expected": c.expected, "recorded": c.recorded, "finite": c.finite,
                "success_rate": c.success_rate, "time_median_ms": c.time_median_ms,
                "time_p95_ms": c.time_p95_ms, "wall_time_s": c.wall_time_s,
            }
            for k, v in sorted(c.outcomes.items()):
                row[f"outcome_{k}"] = v
            row.update(stepped=c.stepped, unsettled=c.unsettled)
            for k, v in c.tuned.items():  # tuned studies: the tuned parameters
                row[f"tuned_{k}"] = v
            for k, v in c.resolved.items():  # the automatic settings as resolved
                row[f"resolved_{k}"] = v
            if c.tuned_value is not None:
                row["tuned_value"] = c.tuned_value
                row["tuned_candidates"] = c.tuned_candidates
                row["tuned_pruned_runs"] = c.tuned_pruned_runs
            for q in quantities(c.rmse, [v.key for v in c.violations]):
                st = c.stat(q)
                row.update({f"{q}_mean": st.mean, f"{q}_std": st.std, f"{q}_median": st.median,
                            f"{q}_q1": st.q1, f"{q}_q3": st.q3})
            rows.append(row)
    df_cols = {k for r in rows for k in r if k.startswith("outcome_")}
    for r in rows:  # a kind absent from a cell counts 0 there
        for k in df_cols:
            r.setdefault(k, 0)
    return rows


def load_results(out: str | Path) -> Results:
    """The results folder ``out`` (written by ``nmpcbench run`` or :func:`run_study`)."""
    out = Path(out)
    study = load_study_dir(out)  # no plugin needed: the records describe their plants
    records = load_records(out, study)
    if not records:
        raise ConfigError(f"{out}: no run records of study {study.name!r} here; run it with "
                          "`nmpcbench run STUDY.toml --out DIR` first")
    return Results(out, study, tuple(records), summarize(study, records))
