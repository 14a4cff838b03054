"""Why a tuned controller fails a benchmark case, measured (for
studies/recorded/benchmarks_tuned_report.md).

    python studies/analysis/benchmarks_diagnose.py STUDY.toml RESULTS [--workers 2] \
        [--true-out RESULTS_true] [--out studies/recorded/benchmarks_tuned_diagnosis.md]

For every (case, controller) of the results folder: success, failure modes, the fraction of
control steps with an input at a bound (within 0.5 % of its range: saturation), the error's
bias and jitter over the last quarter of each run in units of the success band, the RMSE of
the controller's state estimate per state (beside NMPC+EKF's in the same case), and the
step time. For each cell below 80 % success, the same controller with the same (tuned)
parameters runs again on the same seeds fed the true state (``estimator = "true"``): a cell
that then succeeds fails on its estimate, one that still fails on its control.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

import nmpcbench as nb
from nmpcbench.study.runner import cell_run, plant_of
from nmpcbench.study.tuning import TUNED_FILE, apply_tuned, read_tuned

GOAL = 0.8
AT_BOUND = 0.005  # fraction of the input range that counts as "at the bound"


def tuned_study(path: str, results: Path) -> nb.Study:
    """The study as it ran: its tuned parameters from the results folder applied."""
    study = nb.load_study(path)
    kept = read_tuned(results / TUNED_FILE)
    return apply_tuned(study, [t for _, t, _ in kept.values()])


def saturation(res, variant: str, controller: str, seeds, plant) -> float:
    """Fraction of control steps (over the runs) with some input within AT_BOUND of a bound."""
    lo, hi = np.asarray(plant.u_min, float), np.asarray(plant.u_max, float)
    cols = [f"{s.name} [{s.unit}]" for s in plant.inputs]
    hits = steps = 0
    for seed in seeds:
        try:
            tr = res.trajectories(variant, controller, int(seed))
        except nb.ConfigError:  # an errored run has no trajectories
            continue
        u = tr[cols].to_numpy()[:-1]
        u = u[np.isfinite(u).all(axis=1)]
        tol = AT_BOUND * (hi - lo)
        hits += int(np.any((u <= lo + tol) | (u >= hi - tol), axis=1).sum())
        steps += len(u)
    return hits / steps if steps else float("nan")


def offset(res, variant: str, controller: str, seeds, plant, tail: float = 0.25
           ) -> tuple[float, float]:
    """Over the last ``tail`` of each run: the controlled variables' mean error (bias) and
    its std (jitter), each in units of the success band, the largest over the controlled
    variables; medians over the runs. Bias >= 1: the run settles off target; jitter near 1:
    the noise of the loop alone leaves the band."""
    ctrl = [plant.states[i] for i in plant.reference.indices]
    band = np.broadcast_to(np.asarray(plant.success_band if len(plant.success_band)
                                      else np.inf, float), (len(ctrl),))
    bias, jitter = [], []
    for seed in seeds:
        try:
            tr = res.trajectories(variant, controller, int(seed))
        except nb.ConfigError:
            continue
        n = len(tr)
        last = tr.iloc[int(n * (1 - tail)):]
        e = np.column_stack([last[f"{s.name}_ref [{s.unit}]"] - last[f"{s.name} [{s.unit}]"]
                             for s in ctrl]) / band
        bias.append(float(np.max(np.abs(np.nanmean(e, axis=0)))))
        jitter.append(float(np.max(np.nanstd(e, axis=0))))
    return (float(np.median(bias)) if bias else float("nan"),
            float(np.median(jitter)) if jitter else float("nan"))


def cell_rows(res, study: nb.Study) -> list[dict]:
    runs = res.runs
    rows = []
    for v in study.variants:
        spec = cell_run(study, v, v.controllers[0], 0, 0)
        plant = plant_of(spec)
        rmse_cols = [f"rmse_{s.name}" for s in plant.states if f"rmse_{s.name}" in runs]
        for lab in v.controllers:
            r = runs[(runs.variant == v.label) & (runs.controller == lab)]
            if r.empty:
                continue
            outcomes = r.outcome.value_counts().to_dict()
            rows.append({
                "variant": v.label, "controller": lab, "n": len(r),
                "success": float((r.outcome == "success").mean()),
                "failures": ", ".join(f"{k} {n}" for k, n in sorted(outcomes.items())
                                      if k != "success") or "none",
                "saturated": saturation(res, v.label, lab, r.seed, plant),
                "offset": offset(res, v.label, lab, r.seed, plant),
                "rmse": {c[5:]: float(r[c].mean()) for c in rmse_cols},
                "t_med": float(r.time_median_ms.median()),
                "t_p95": float(r.time_p95_ms.median()),
                "ISE": float(r.ISE.median()),
            })
    return rows


def true_state_twin(study: nb.Study, failing: list[tuple[str, str]]) -> nb.Study:
    """The failing cells with the same parameters, fed the true state."""
    labels = {lab for _, lab in failing}
    variants = []
    for v in study.variants:
        mine = tuple(lab for lab in v.controllers if (v.label, lab) in failing)
        if mine:
            cp = {lab: {**p, "estimator": "true"} for lab, p in v.controller_params.items()
                  if lab in mine}
            cp.update({lab: {"estimator": "true"} for lab in mine if lab not in cp})
            variants.append(dataclasses.replace(v, controllers=mine, controller_params=cp))
    controllers = tuple(dataclasses.replace(c, tune=()) for c in study.controllers
                        if c.label in labels)
    return dataclasses.replace(study, name=study.name + "_true_state", tuning=None, tuned=(),
                               variants=tuple(variants), controllers=controllers,
                               reference=(), figures=())


def _g(x: float) -> str:
    return "—" if x is None or not np.isfinite(x) else f"{x:.3g}"


def render(rows: list[dict], true_rows: dict, reference: str) -> str:
    out = [f"Success, failure modes, saturation (share of control steps with an input within "
           f"{100 * AT_BOUND:.1f} % of its range from a bound), bias / jitter (over the last "
           "quarter of each run, the controlled variables' mean error and its std in units of "
           "the success band, the largest over the variables, median over the runs), RMSE of "
           "the controller's state "
           f"estimate (mean over runs; {reference}'s EKF beside it), step time (median of the "
           "runs' median and p95, ms, loaded 2-core machine) and median ISE; for a cell below "
           f"{100 * GOAL:.0f} %: the same parameters fed the true state (success, median ISE)."]
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        ref = next((r for r in mine if r["controller"] == reference), None)
        out += ["", f"### {variant}", "",
                "| controller | success | failures | saturated | bias / jitter | estimate RMSE "
                f"(EKF of {reference}) | t med / p95 [ms] | ISE median | true state: success, "
                "ISE |", "|---|---|---|---|---|---|---|---|---|"]
        for r in mine:
            est = ", ".join(f"{k} {_g(x)}" + (f" ({_g(ref['rmse'][k])})" if ref and
                                             r is not ref else "")
                            for k, x in r["rmse"].items())
            t = true_rows.get((variant, r["controller"]))
            ts = "" if t is None else f"{100 * t['success']:.0f} %, {_g(t['ISE'])}"
            out.append(f"| {r['controller']} | {100 * r['success']:.0f} % ({r['n']}) | "
                       f"{r['failures']} | {100 * r['saturated']:.0f} % | "
                       f"{_g(r['offset'][0])} / {_g(r['offset'][1])} | {est} | "
                       f"{_g(r['t_med'])} / {_g(r['t_p95'])} | {_g(r['ISE'])} | {ts} |")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study")
    ap.add_argument("results", type=Path)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--true-out", type=Path)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    study = tuned_study(a.study, a.results)
    res = nb.load_results(a.results)
    rows = cell_rows(res, study)
    failing = [(r["variant"], r["controller"]) for r in rows if r["success"] < GOAL]
    true_rows: dict = {}
    if failing:
        twin = true_state_twin(study, failing)
        out = a.true_out or a.results.with_name(a.results.name + "_true_state")
        tres = nb.run_study(twin, out, workers=a.workers, progress=False)
        true_rows = {(r["variant"], r["controller"]): r
                     for r in cell_rows(nb.load_results(out), twin)}
        del tres
    ref = study.reference[0] if study.reference else ""
    text = render(rows, true_rows, ref)
    if a.out:
        a.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
