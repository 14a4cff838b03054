"""Figures of a study's results folder, written as PNG and PDF under ``DIR/figures/``.

- ``trajectories``: per comparison and controller, the closed loop of the first seed (true,
  estimated and measured states, inputs, set points), like the paper's Figs. 3, 4, 8, 9, 11, 12.
  By default only for the study's reference controllers (:func:`shown_trajectories`; a
  comparison without one shows its first controller): a figure is about a second of CPU, and
  Table 5 has 76 cells. ``all_trajectories`` draws every controller's;
- ``sensitivity``: per swept parameter, the controlled variables and inputs for each value and
  the mean ISE ± std against the value, like Fig. 5 (the statistics of the study summary, the
  same numbers as the tables);
- ``rmse_runs``: the running mean of the estimation RMSE over the runs (in seed order) against
  the number of runs, like Fig. 6 (runs that diverged or errored are left out, as in the
  summary);
- ``compute_time``: the distribution of the compute time per step of each controller.

:func:`figure_files` lists the figures of a folder per comparison, from the same file names
the writers use (the study page embeds them in this order).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from itertools import islice
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from nmpcbench.report.figures import plot_run
from nmpcbench.study.config import Study, slug
from nmpcbench.study.plants import record_plant
from nmpcbench.study.records import load_run
from nmpcbench.study.runner import RunSpec, iter_runs, plant_of
from nmpcbench.study.summary import Summary, summarize, value


def _save(fig, base: Path) -> list[Path]:
    base.parent.mkdir(parents=True, exist_ok=True)
    paths = _paths(base)
    for p in paths:
        fig.savefig(p, dpi=130)
    plt.close(fig)
    return paths


# matplotlib >= 3.10 spells vert=False as orientation="horizontal" (and deprecates vert)
_HORIZONTAL = ({"orientation": "horizontal"} if tuple(
    int(p) for p in matplotlib.__version__.split(".")[:2]) >= (3, 10) else {"vert": False})


def _paths(base: Path) -> list[Path]:
    # not with_suffix: labels such as "w_TE=0.5" contain dots
    return [base.parent / f"{base.name}.png", base.parent / f"{base.name}.pdf"]


def sweep_groups(v, study: Study) -> dict[tuple[str, str], list]:
    """(base label, swept key) -> the controllers of the sweep on comparison ``v``."""
    groups: dict[tuple[str, str], list] = {}
    for lab in v.controllers:
        c = study.controller(lab)
        if c.sweep_key is not None:
            groups.setdefault((c.base_label, c.sweep_key), []).append(c)
    return groups


def _trajectory_dir(out: Path, variant: str) -> Path:
    return out / "figures" / "trajectories" / slug(variant)


def _sensitivity_base(out: Path, variant: str, base: str, key: str) -> Path:
    return out / "figures" / f"sensitivity_{slug(variant)}_{slug(base)}_{slug(key)}"


def _rmse_base(out: Path, variant: str) -> Path:
    return out / "figures" / f"rmse_runs_{slug(variant)}"


def _compute_time_base(out: Path) -> Path:
    return out / "figures" / "compute_time"


def _seed_of(path: Path) -> int:
    tail = path.stem.rsplit("_seed", 1)[-1]
    return int(tail) if tail.isdigit() else -1


def figure_files(out: str | Path, study: Study, suffix: str = ".png") -> list[
        tuple[str | None, Path]]:
    """The figure files in ``out`` as (comparison label, path), comparison by comparison in
    the study's order (trajectories by controller and seed, sensitivity, RMSE), then the
    study-wide ones (label None). Only files that exist."""
    out = Path(out)

    def file(base: Path) -> Path:
        return base.parent / f"{base.name}{suffix}"

    found: list[tuple[str | None, Path]] = []
    for v in study.variants:
        tdir = _trajectory_dir(out, v.label)
        for lab in v.controllers:
            runs = sorted(tdir.glob(f"{slug(lab)}_seed*{suffix}"), key=_seed_of)
            found += [(v.label, p) for p in runs]
        for base, key in sweep_groups(v, study):
            found.append((v.label, file(_sensitivity_base(out, v.label, base, key))))
        found.append((v.label, file(_rmse_base(out, v.label))))
    found.append((None, file(_compute_time_base(out))))
    return [(lab, p) for lab, p in found if p.is_file()]


def _cells(records: Sequence[dict]) -> dict[tuple[str, str], list[dict]]:
    cells: dict[tuple[str, str], list[dict]] = {}
    for r in sorted(records, key=lambda r: r["seed"]):
        cells.setdefault((r["variant"], r["controller"]), []).append(r)
    return cells


def _first_specs(study: Study) -> dict[tuple[str, str], RunSpec]:
    out: dict[tuple[str, str], RunSpec] = {}
    n_cells = sum(len(v.controllers) for v in study.variants)
    for s in islice(iter_runs(study), n_cells):  # the first runs: seed 0 of every cell
        out.setdefault((s.variant, s.controller), s)
    return out


def _trajectory_figure(job: tuple[Path, dict, RunSpec, list[Path], str]) -> list[Path]:
    out, rec, spec, paths, title = job
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    plant = plant_of(spec)
    plot_run(load_run(out, rec, plant.info), plant, paths, title)
    return paths


def _trajectory_jobs(out: Path, study: Study, records: Sequence[dict]) -> list[tuple]:
    specs = _first_specs(study)
    jobs = []
    for (variant, ctrl), recs in _cells(records).items():
        rec = next((r for r in recs if r.get("trajectories")), None)
        if rec is None:
            continue
        base = _trajectory_dir(out, variant) / f"{slug(ctrl)}_seed{rec['seed']}"
        jobs.append(("trajectory", (out, rec, specs[(variant, ctrl)], _paths(base),
                                    f"{ctrl} on {variant}, seed {rec['seed']} "
                                    f"({rec['outcome']})")))
    return jobs


def _render(job: tuple[str, tuple]) -> list[Path]:
    """One job of :func:`_render_all`: a trajectory figure, or a whole figure kind."""
    what, arg = job
    if what == "trajectory":
        return _trajectory_figure(arg)
    kind, out, study, records, summary = arg
    return KINDS[kind](out, study, records, summary)


def _render_all(jobs: list[tuple[str, tuple]]) -> list[Path]:
    """The figures of ``jobs``, in their order. They are independent, so they render on every
    core this process may use (local processes, forked), the whole-kind jobs (several figures
    each) started first; serially where there is one core or no fork."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    workers = min(len(jobs), cores or 1)
    if workers < 2 or "fork" not in mp.get_all_start_methods():
        return [p for job in jobs for p in _render(job)]
    first = sorted(range(len(jobs)), key=lambda i: jobs[i][0] == "trajectory")
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("fork")) as pool:
        futures = {i: pool.submit(_render, jobs[i]) for i in first}
        return [p for i in range(len(jobs)) for p in futures[i].result()]


def trajectories(out: Path, study: Study, records: Sequence[dict],
                 summary: Summary | None = None) -> list[Path]:
    """One figure per comparison and controller: the run of its first recorded seed, rendered
    on every core (:func:`_render_all`: the same files in the same order as serially)."""
    return _render_all(_trajectory_jobs(out, study, records))


def shown_trajectories(study: Study, records: Sequence[dict]) -> list[dict]:
    """The records whose trajectories are drawn by default: per comparison, those of the
    study's reference controllers (every controller when the study names none; the first
    controller of a comparison that has no reference)."""
    refs, shown = set(study.reference), set()
    for v in study.variants:
        picked = [c for c in v.controllers if c in refs] if refs else list(v.controllers)
        shown |= {(v.label, c) for c in picked or v.controllers[:1]}
    return [r for r in records if (r["variant"], r["controller"]) in shown]


def sensitivity(out: Path, study: Study, records: Sequence[dict],
                summary: Summary | None = None) -> list[Path]:
    """Per comparison and swept parameter: controlled variables, inputs (first seed), and
    mean ISE ± std (ddof 1, from the summary) over the finite runs against the value."""
    cells, specs, written = _cells(records), _first_specs(study), []
    summary = summarize(study, records) if summary is None else summary
    for v in study.variants:
        comp = summary.comparison(v.label)
        for (base, key), members in sweep_groups(v, study).items():
            plant = plant_of(specs[(v.label, members[0].label)])
            idx = list(plant.reference.indices)
            nc, s = len(idx), plant.nu
            fig, axes = plt.subplots(nc + s + 1, 1, figsize=(7, 1.9 * (nc + s + 1) + 0.6))
            ise = []
            for j, c in enumerate(members):
                recs = [r for r in cells.get((v.label, c.label), []) if r.get("trajectories")]
                st = comp.cell(c.label).criteria["ISE"]
                ise.append((c.sweep_value, st.mean, st.std))  # std NaN from one run: no bar
                if not recs:
                    continue
                run = load_run(out, recs[0], plant.info)
                col = plt.cm.viridis(j / max(len(members) - 1, 1))
                for i, xi in enumerate(idx):
                    axes[i].plot(run.t, run.x[:, xi], color=col, lw=1.1,
                                 label=f"{key} = {c.sweep_value}")
                for i in range(s):
                    axes[nc + i].step(run.t[:-1], run.u[:, i], where="post", color=col, lw=1.0)
            t = np.arange(plant.n_steps + 1) * plant.dt
            for i, xi in enumerate(idx):
                axes[i].step(t, plant.reference.at(t)[:, i], "k:", where="post", lw=1.0,
                             label="set point")
                sig = plant.states[xi]
                axes[i].set_ylabel(f"{sig.name} [{sig.unit}]")
            axes[0].legend(fontsize=7, ncol=3)
            for i in range(s):
                sig = plant.inputs[i]
                axes[nc + i].set_ylabel(f"{sig.name} [{sig.unit}]")
            axes[nc + s - 1].set_xlabel(f"t [{plant.time_unit}]")
            ax = axes[-1]
            xs = np.arange(len(ise))
            ax.errorbar(xs, [m for _, m, _ in ise], yerr=[e for _, _, e in ise], fmt="o-")
            ax.set_xticks(xs, [str(val) for val, _, _ in ise])
            ax.set_xlabel(key)
            ax.set_ylabel(f"ISE ({study.convention})")
            fig.suptitle(f"{base} on {v.label}: sensitivity to {key}", fontsize=9)
            fig.tight_layout()
            written += _save(fig, _sensitivity_base(out, v.label, base, key))
    return written


def rmse_runs(out: Path, study: Study, records: Sequence[dict],
              summary: Summary | None = None) -> list[Path]:
    """Per comparison: running mean of the estimation RMSE of each unmeasured state against
    the number of runs, one line per controller (only cells with several runs)."""
    cells, written = _cells(records), []
    for v in study.variants:
        recs0 = next((cells[(v.label, c)] for c in v.controllers if (v.label, c) in cells), [])
        if not recs0 or len(recs0) < 2:
            continue
        info = record_plant(study, recs0[0])
        states, names, units = info.unmeasured, info.state_names, info.state_units
        if not states:
            continue
        fig, axes = plt.subplots(len(states), 1, figsize=(6.5, 2.4 * len(states) + 0.6),
                                 squeeze=False)
        for lab in v.controllers:
            recs = cells.get((v.label, lab), [])
            for ax, i in zip(axes[:, 0], states, strict=True):
                draw_running_rmse(ax, recs, names[i], label=lab)
        for ax, i in zip(axes[:, 0], states, strict=True):
            finish_rmse_axis(ax, f"RMSE {names[i]} [{units[i]}]")
        axes[-1, 0].set_xlabel("number of runs")
        fig.suptitle(f"{v.label}: running mean of the estimation RMSE", fontsize=9)
        fig.tight_layout()
        written += _save(fig, _rmse_base(out, v.label))
    return written


def running_mean(values: Sequence[float] | np.ndarray) -> np.ndarray:
    """Mean of the finite values among the first 1, 2, ... entries (NaN entries are skipped;
    NaN until the first finite one). Its last entry is the summary's mean of the cell."""
    v = np.asarray(values, float)
    ok = np.isfinite(v)
    count = np.cumsum(ok)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.cumsum(np.where(ok, v, 0.0)) / count, np.nan)


def draw_running_rmse(ax, records: Sequence[dict], state: str, label: str, **style) -> bool:
    """The running mean of the RMSE of ``state`` over ``records`` (seed order) against the
    number of runs; runs that do not count are skipped as in the summary. False (nothing
    drawn) when no run has a finite non-zero RMSE (an oracle's zero error says nothing)."""
    vals = np.asarray([value(r, f"rmse_{state}") for r in records], float)
    if not np.any(np.isfinite(vals)) or np.nanmax(vals) == 0:
        return False
    ax.plot(np.arange(1, vals.size + 1), running_mean(vals), lw=1.2, label=label, **style)
    return True


def finish_rmse_axis(ax, ylabel: str) -> None:
    """Log scale when the lines lie far apart; label and legend."""
    ys = np.concatenate([ln.get_ydata() for ln in ax.get_lines()] or [np.zeros(0)])
    ys = ys[np.isfinite(ys) & (ys > 0)]
    if ys.size and ys.max() > 20 * ys.min():
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)


def compute_time(out: Path, study: Study, records: Sequence[dict],
                 summary: Summary | None = None) -> list[Path]:
    """Box plots of the compute time per step (ms, log scale), per comparison."""
    cells = _cells(records)
    variants = [v for v in study.variants if any((v.label, c) in cells for c in v.controllers)]
    if not variants:
        return []
    fig, axes = plt.subplots(len(variants), 1, figsize=(7, 1.2 + 0.45 * max(
        len(v.controllers) for v in variants) * len(variants)), squeeze=False, sharex=True)
    for ax, v in zip(axes[:, 0], variants, strict=True):
        data, labels = [], []
        for lab in v.controllers:
            ms = np.concatenate([np.asarray(r.get("step_time_ms", []), float)
                                 for r in cells.get((v.label, lab), [])] or [np.zeros(0)])
            if ms.size:
                data.append(np.maximum(ms, 1e-4))
                labels.append(lab)
        if data:
            ax.boxplot(data, whis=(5, 95), showfliers=False, **_HORIZONTAL)
            ax.set_yticks(range(1, len(labels) + 1), labels, fontsize=7)
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.invert_yaxis()  # the study's first controller on top
        ax.set_title(v.label, fontsize=8)
    axes[-1, 0].set_xlabel("compute time per control step [ms] (box: quartiles, whiskers: "
                           "5-95 %)")
    fig.tight_layout()
    return _save(fig, _compute_time_base(out))


KINDS: dict[str, Any] = {"trajectories": trajectories, "sensitivity": sensitivity,
                         "rmse_runs": rmse_runs, "compute_time": compute_time}


def plot_study(out: str | Path, study: Study, records: Sequence[dict],
               kinds: Sequence[str] | None = None, summary: Summary | None = None,
               all_trajectories: bool = False) -> list[Path]:
    """Write the figures ``kinds`` (default: the study's ``figures``); return their paths.
    Trajectories of the reference controllers only (:func:`shown_trajectories`) unless
    ``all_trajectories``. Statistics come from ``summary`` (default: :func:`summarize` of the
    records, the same numbers as the tables)."""
    out = Path(out)
    kinds = list(kinds or study.figures)
    if summary is None and "sensitivity" in kinds:
        summary = summarize(study, records)
    jobs: list[tuple[str, tuple]] = []
    for kind in kinds:  # every figure kind renders at the same time as the others
        if kind == "trajectories":
            shown = records if all_trajectories else shown_trajectories(study, records)
            jobs += _trajectory_jobs(out, study, shown)
        else:
            jobs.append(("kind", (kind, out, study, records, summary)))
    return _render_all(jobs)
