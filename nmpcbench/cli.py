"""Command line: ``nmpcbench run | table | html | plot | check | baseline | list | simulate |
tune``."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import signal
import sys
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from nmpcbench.core.errors import ConfigError, NmpcbenchError
from nmpcbench.core.interfaces import declared_space_of
from nmpcbench.core.metrics import CONVENTIONS, CRITERIA, evaluate
from nmpcbench.core.noise import KINDS
from nmpcbench.plugins import registry
from nmpcbench.plugins.params import choices, parse_assignments
from nmpcbench.report.tables import FORMATS
from nmpcbench.study.samplers import DEFAULT_SAMPLER, SAMPLERS
from nmpcbench.study.tuning_metric import METRICS as TUNING_METRICS


def _integer_at_least(minimum: int, fix: str) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``; ``fix`` says what to give."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer; {fix}") from None
        if value < minimum:
            word = "is negative" if value < 0 <= minimum else "is too small"
            raise argparse.ArgumentTypeError(f"{value} {word}; {fix}")
        return value

    return parse


_seed = _integer_at_least(0, "give a seed >= 0")
_count = _integer_at_least(1, "give 1 or more")


def _positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{value}: give a finite number > 0")
    return value


def _search_range(text: str) -> tuple[str, tuple[float, float]]:
    """argparse type of ``tune --range``: ``KEY=LOW:HIGH`` with finite LOW < HIGH."""
    key, sep, rng = text.partition("=")
    lo, sep2, hi = rng.partition(":")
    try:
        if not (sep and sep2 and key.strip()):
            raise ValueError
        bounds = (float(lo), float(hi))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: write KEY=LOW:HIGH with two numbers, e.g. kp=0.1:10") from None
    if not (np.all(np.isfinite(bounds)) and bounds[0] < bounds[1]):
        raise argparse.ArgumentTypeError(f"{text!r}: give finite numbers with LOW < HIGH")
    return key.strip(), bounds


def _split_sets(items: list[str] | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """``--set`` assignments -> (controller params, plant overrides ``plant.KEY``)."""
    values = parse_assignments(items)
    plant = {k.removeprefix("plant."): v for k, v in values.items() if k.startswith("plant.")}
    ctrl = {k: v for k, v in values.items() if not k.startswith("plant.")}
    return ctrl, plant


def cmd_list(args: argparse.Namespace) -> int:
    print("plants:")
    for name in registry.names("plant"):
        entry = registry.plant_entry(name)
        print(f"  {name:14s} {entry.summary}")
        for case, text in entry.cases.items():
            print(f"    --case {case:9s} {text}")
    for kind in ("controller", "estimator"):
        print(f"{kind}s:")
        for name in registry.names(kind):
            cls = getattr(registry, f"{kind}_class")(name)
            print(f"  {name:14s} {getattr(cls, 'summary', '')}")
            for key, (values, default) in choices(getattr(cls, "Config", None)).items():
                shown = " | ".join(f"{v}*" if v == default else str(v) for v in values)
                print(f"    {key} = {shown}")
    print("(* the default; an option without one is set by another, e.g. CACC's variant; "
          "every parameter: the plugin's docstring; try one with `nmpcbench simulate --set "
          "KEY=VALUE`)")
    return 0


def _print_metrics(metrics: dict[str, Any], plant, convention: str) -> None:
    unit, tu = plant.reference.report_unit, plant.time_unit
    print(f"status: {metrics['status']}    criteria on the controlled variable(s) in {unit}, "
          f"time in {tu}, convention '{convention}'")
    print("  " + "  ".join(f"{c:>12s}" for c in CRITERIA))
    print("  " + "  ".join(f"{metrics[c]:12.5g}" for c in CRITERIA))
    rm = {k[5:]: v for k, v in metrics.items() if k.startswith("rmse_")}
    print("estimation RMSE: " + ", ".join(
        f"{k} {v:.4g} {s.unit}" for (k, v), s in zip(rm.items(), plant.states, strict=True)))
    print(f"effort (deviation from u_ss) {metrics['effort']:.4g}, absolute "
          f"{metrics['effort_abs']:.4g}; over {metrics.get('steps', 0)} set-point step(s): "
          f"settling {metrics['settling_time']:.4g} {tu}, overshoot "
          f"{metrics['overshoot_pct']:.3g} %, rise {metrics['rise_time']:.4g} {tu}")
    print(f"step time: median {metrics['time_median_ms']:.3f} ms, p95 "
          f"{metrics['time_p95_ms']:.3f} ms, max {metrics['time_max_ms']:.3f} ms")


def cmd_simulate(args: argparse.Namespace) -> int:
    from nmpcbench.core.simulate import simulate

    ctrl_params, plant_over = _split_sets(args.set)
    if args.estimator:
        ctrl_params["estimator"] = args.estimator
    plant = registry.create_plant(args.plant, args.case, args.noise, **plant_over)
    controller = registry.create_controller(args.controller, ctrl_params)
    from nmpcbench.core.simulate import prediction_model

    model = prediction_model(plant, args.model)
    result = simulate(plant, controller, args.seed, duration=args.duration, model=model)
    from nmpcbench.core.steady import SteadyInputs

    metrics = evaluate(result, args.convention, steady=SteadyInputs.of(plant),
                       band=plant.success_band)
    print(f"{args.controller} on {plant.name} ({plant.case}, {plant.process_noise.kind} noise), "
          f"seed {args.seed}, {result.n_steps} steps of {plant.dt} {plant.time_unit}")
    _print_metrics(metrics, plant, args.convention)
    if result.status != "ok":
        print(f"run {result.status}: {result.message}")
    if args.plot:
        from nmpcbench.report.figures import plot_run

        plot_run(result, plant, args.plot, f"{args.controller} on {plant.name} {plant.case}")
        print(f"figure written to {args.plot}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(metrics, fh, indent=2)
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    """A one-cell study's tuning phase (:mod:`nmpcbench.study.tuning`), without evaluation."""
    from nmpcbench.plugins.space import declared_space, parse_space
    from nmpcbench.study.spec import ControllerSpec, Study, Tuning, Variant
    from nmpcbench.study.tuning import evaluator, plan, tune_cell, untuned_point
    from nmpcbench.study.tuning_metric import racing_for
    from nmpcbench.tune import TUNING_FIRST_SEED

    fixed, plant_over = _split_sets(args.set)
    cls: Any = registry.controller_class(args.controller)
    where = f"tune {args.controller}"
    if args.range:
        dims = parse_space(cls.Config, {k: list(v) for k, v in args.range}, f"{where} --range")
    elif declared_space_of(cls):
        dims = declared_space(cls, where)
    else:
        raise ConfigError(f"tune: controller {args.controller!r} declares no default search "
                          "ranges; give them with --range KEY=LOW:HIGH")
    registry.create_controller(args.controller, fixed)  # the fixed parameters, checked
    plant = registry.create_plant(args.plant, args.case, args.noise, **plant_over)
    first = TUNING_FIRST_SEED if args.first_seed is None else args.first_seed
    seeds = tuple(range(first, first + args.seeds))
    # the default budget: as many candidates as differential evolution evaluated before
    budget = args.budget or len(seeds) * args.popsize * len(dims) * (args.maxiter + 1)
    tuning = Tuning(budget=budget, seeds=seeds, metric=args.metric, sampler=args.sampler,
                    sampler_seed=args.seed, batch=8, penalty=1e9,
                    racing=racing_for(args.metric, args.racing, "tune --racing",
                                      f"use --metric success+{args.metric} or drop --racing"))
    variant = Variant(f"{plant.name} {plant.case}", args.plant, args.case, args.noise,
                      plant_over, None, (args.controller,), {}, None)
    study = Study(name="tune", path=where, description="", runs=1, seed=0, convention="sum",
                  reference=(), tail=0.25, imports=(), figures=(), bootstrap=2000,
                  confidence=0.95, variants=(variant,), tuning=tuning,
                  controllers=(ControllerSpec(args.controller, args.controller, fixed,
                                              base_label=args.controller,
                                              tune=tuple(d.describe() for d in dims)),))

    def progress(n: int, value: float) -> None:
        print(f"  {n:5d} candidates, best mean {args.metric} {value:.6g}", flush=True)

    print(f"{plan(tuning)} ({args.sampler})", flush=True)
    with evaluator(args.workers) as evaluate:
        res = tune_cell(study, variant, args.controller, evaluate, progress,
                        start=untuned_point(study, variant, args.controller, dims))
    print(f"best {args.metric} (mean over seeds {seeds[0]}..{seeds[-1]}): {res.value:.6g}")
    print("parameters: " + " ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                                    for k, v in res.params.items()))
    return 0


def _write_tables(out, summary) -> None:
    from nmpcbench.pipeline import write_tables

    write_tables(out, summary)


def _write_page(out, study, records, summary):
    from nmpcbench.report.html import write_page

    return write_page(out, study, records, summary)


def cmd_run(args: argparse.Namespace) -> int:
    from nmpcbench.pipeline import run_study
    from nmpcbench.report.tables import render

    res = run_study(args.study, args.out, runs=args.runs, seed=args.seed, force=args.force,
                    workers=args.workers, scheduler=args.scheduler, progress=not args.quiet,
                    other_code=args.other_code, overwrite=args.overwrite, repair=args.repair,
                    plots=not args.no_plots, log=lambda line: print(line, file=sys.stderr))
    print(render(res.summary, "md" if args.wide else "terminal"))
    return 0


def cmd_table(args: argparse.Namespace) -> int:
    from pathlib import Path

    from nmpcbench.report.tables import render
    from nmpcbench.study.summary import summarize_dir

    study, records, summary = summarize_dir(args.dir)
    _write_tables(Path(args.dir), summary)
    _write_page(Path(args.dir), study, records, summary)
    print(render(summary, args.format), end="" if args.format == "csv" else "\n")
    return 0


def cmd_html(args: argparse.Namespace) -> int:
    from nmpcbench.study.summary import summarize_dir

    study, records, summary = summarize_dir(args.dir)
    print(_write_page(args.dir, study, records, summary))
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    if args.paper is not None:
        return _plot_paper(args)
    if args.dir is None:
        raise ConfigError("plot: give a results folder DIR, or --paper RESULTS_ROOT for the "
                          "paper's figures")
    from nmpcbench.report.study_figures import plot_study
    from nmpcbench.study.summary import summarize_dir

    study, records, summary = summarize_dir(args.dir)
    figs = plot_study(args.dir, study, records, args.kind, summary=summary,
                      all_trajectories=args.all_trajectories)
    for f in figs:
        print(f)
    _write_page(args.dir, study, records, summary)  # the page embeds the figures
    return 0


def _plot_paper(args: argparse.Namespace) -> int:
    from pathlib import Path

    from nmpcbench.report.paper_figures import DEFAULT_CONTROLLERS, write_paper_figures

    if args.dir is not None or args.kind or args.all_trajectories:
        raise ConfigError("plot --paper RESULTS_ROOT takes no DIR, no --kind and no "
                          "--all-trajectories; plot one "
                          "results folder with `nmpcbench plot DIR`")
    out = Path(args.out) if args.out else Path(args.paper) / "paper_figures"
    res = write_paper_figures(args.paper, out, numbers=args.figure,
                              controllers=args.controller or DEFAULT_CONTROLLERS,
                              seed=args.seed, formats=args.format or ("png",))
    for path, what in res.written:
        print(f"{path}  ({what})")
    for note in res.notes:
        print(f"note: {note}", file=sys.stderr)
    for line in res.missing:
        print(f"missing: {line}", file=sys.stderr)
    for line in res.failed:
        print(f"error: {line}", file=sys.stderr)
    return 2 if res.missing or res.failed else 0


def cmd_check(args: argparse.Namespace) -> int:
    from nmpcbench.study import baseline
    from nmpcbench.study import baseline_runs as tiers
    from nmpcbench.study.summary import summarize_dir

    base = baseline.load(args.baseline)
    _, records, summary = summarize_dir(args.dir)
    bands, n, notes = baseline.check(summary, base)
    fails: list[baseline.Failure] = list(bands)
    tier, why = baseline.select_tier(tiers.path_of(records), base)
    print(f"tier: {tier} ({why})")
    if fails and n == 0:
        for f in fails:
            print(f"FAIL {f}")
        print(f"the results are not those of the baseline's study and seeds ({args.baseline})")
        return 1
    now = tiers.run_values(records)
    moved: list = []
    if tier == "exact":
        moved = tiers.exact(now, base.runs_recorded, base.exact_tolerance)
    elif tier == "statistical":
        for (comp, ctrl), text in base.detects.items():
            print(f"cell {comp} / {ctrl}: {text}")
        paired, k = tiers.paired(now, base.runs_recorded, base.alpha)
        fails, n = [*fails, *paired], n + k
    for f in fails:
        print(f"FAIL {f}")
    for note in notes:
        print(f"note {note}")
    for m in moved[:tiers.LISTED]:
        print(f"MOVED {m}")
    runs_moved = len({(m.comparison, m.controller, m.seed) for m in moved})
    if len(moved) > tiers.LISTED:
        print(f"MOVED ... and {len(moved) - tiers.LISTED} more changes")
    if moved:
        print(f"{runs_moved} of {len(base.runs_recorded)} runs moved ({len(moved)} changes "
              f"beyond the relative tolerance {base.exact_tolerance:g}; {args.baseline})")
    if fails:
        print(f"{len(fails)} of {n} checks failed ({args.baseline})")
    if fails or moved:
        return 1
    extra = f" and all {len(base.runs_recorded)} runs reproduced" if tier == "exact" else ""
    print(f"all {n} checks passed{extra} ({args.baseline})")
    return 0


def cmd_baseline(args: argparse.Namespace) -> int:
    from nmpcbench.study import baseline_record as br

    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: give 1 or more")
    paths = [br.check_path(p) for p in args.path] if args.path else list(br.DEFAULT_PATHS)
    seeds = args.seeds if args.seeds else list(br.DEFAULT_SEEDS)
    if any(s < 0 for s in seeds) or len(set(seeds)) < len(seeds) or len(seeds) < 2:
        raise ConfigError(f"--seeds {seeds}: give at least two distinct base seeds >= 0")
    workers = args.workers or os.cpu_count() or 1
    n = 2 + len(paths) + len(seeds)
    print(f"baseline of {args.study}: {n} runs of the study (recorded, its repeat, "
          f"{len(paths)} paths, {len(seeds)} other seeds) on {min(workers, n)} processes",
          file=sys.stderr)
    words = ["baseline", args.study, "--out", args.out]  # what decides the baseline's numbers
    words += ["--seed", str(args.seed)] if args.seed is not None else []
    words += ["--runs", str(args.runs)] if args.runs is not None else []
    words += ["--seeds", *map(str, seeds)] if args.seeds else []
    for p in args.path or []:
        words += ["--path", p]
    command = "nmpcbench " + " ".join(shlex.quote(w) for w in words)
    rows = br.record(args.study, args.out, command=command, seed=args.seed, runs=args.runs,
                     paths=paths, seeds=seeds, workers=workers, keep=args.keep,
                     log=lambda m: print(m, file=sys.stderr))
    print(f"baseline with {len(rows)} checks written to {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nmpcbench", description=__doc__)
    ap.add_argument("--debug", action="store_true", default=False,
                    help="show the Python traceback of an error instead of one line")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run a study (Monte Carlo, in parallel), print its table")
    p.add_argument("study", help="study file (TOML) or a shipped study's name, e.g. quick")
    p.add_argument("--out", help="results folder (default results/<study name>); resumes")
    p.add_argument("--workers", type=_count, help="local processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDR", help="Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--runs", type=_count, help="Monte Carlo runs per cell (overrides the file)")
    p.add_argument("--seed", type=_seed, help="base seed (overrides the file)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--wide", action="store_true", help="print every column (the Markdown "
                   "tables); by default the printed summary fits 120 columns")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--other-code", choices=("refuse", "rerun", "accept"), default="refuse",
                   help="records in --out made by other code or on another evaluation path "
                        "(source, compiler and flags, casadi/numpy, CPU): refuse to resume "
                        "(default), rerun them, or accept them")
    p.add_argument("--force", action="store_true", help="run a study above the caps (more "
                   "than 100000 runs, a sweep of more than 1000 values, a file over 1 MB)")
    p.add_argument("--overwrite", action="store_true", help="replace the results in --out "
                   "(another study's, or records made on another evaluation path)")
    p.add_argument("--repair", action="store_true", help="re-run the runs whose records in "
                   "--out are damaged (truncated JSON, missing keys, missing NPZ)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("table", help="the comparison table of a results folder")
    p.add_argument("dir")
    p.add_argument("--format", choices=FORMATS, default="md")
    p.set_defaults(func=cmd_table)

    p = sub.add_parser("html", help="write the study page DIR/index.html again (tables, "
                       "figures, study file, code and machine in one self-contained file)")
    p.add_argument("dir")
    p.set_defaults(func=cmd_html)

    p = sub.add_parser("plot", help="figures of a results folder (PNG and PDF), or with "
                       "--paper the paper's figures from the shipped studies' folders")
    p.add_argument("dir", nargs="?", help="results folder (not with --paper)")
    p.add_argument("--kind", action="append", choices=("trajectories", "sensitivity",
                                                       "rmse_runs", "compute_time"),
                   help="only these figures (repeatable; default: the study's list)")
    p.add_argument("--all-trajectories", action="store_true",
                   help="the trajectories of every controller (default: of the study's "
                        "reference controllers, as `nmpcbench run` draws them)")
    p.add_argument("--paper", metavar="RESULTS_ROOT",
                   help="the paper's Figs. 3-6, 8, 9, 11, 12 from the folders of the shipped "
                        "studies under RESULTS_ROOT (RESULTS_ROOT/<study name>)")
    p.add_argument("--out", metavar="DIR", help="with --paper: where the figures go (default "
                   "RESULTS_ROOT/paper_figures)")
    p.add_argument("--figure", type=int, action="append", metavar="N",
                   help="with --paper: only figure N (repeatable; default all)")
    p.add_argument("--controller", action="append", metavar="LABEL",
                   help="with --paper: the controller shown, one file each (repeatable; "
                        "default CACC and 'CACC (robust)')")
    p.add_argument("--seed", type=_seed, help="with --paper: the run shown (default: each "
                   "study's first seed)")
    p.add_argument("--format", action="append", choices=("png", "pdf", "svg"),
                   help="with --paper: file format (repeatable; default png)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("check", help="compare a results folder with a baseline (exit 1 if off)")
    p.add_argument("dir")
    p.add_argument("--baseline", required=True, metavar="FILE")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("baseline", help="record a regression baseline: runs the study on the "
                       "recorded seeds on several evaluation paths and on other base seeds, "
                       "and sets each tolerance from what they measure")
    p.add_argument("study", help="study file (TOML) or a shipped study's name, e.g. quick")
    p.add_argument("--out", required=True, metavar="FILE", help="baseline file to write")
    p.add_argument("--seed", type=_seed, help="base seed CI re-runs (default: the study's)")
    p.add_argument("--runs", type=_count, help="runs per cell (default: the study's)")
    p.add_argument("--seeds", type=_seed, nargs="+", metavar="S",
                   help="other base seeds for the seed spread (default 1000 2000 ... 6000)")
    p.add_argument("--path", action="append", metavar="PATH",
                   help="evaluation path to measure, repeatable: interpreted, compiled, "
                        "cflags=FLAGS, ulp=K (default: interpreted, -O0, -O3 -march=native, "
                        "-O2 -mfma, -O2 -ffast-math, ulp +1, -1, +2)")
    p.add_argument("--workers", type=_count, help="studies run at once (default: all cores)")
    p.add_argument("--keep", metavar="DIR", help="keep the measurement folders here (an "
                   "existing one resumes); default: a temporary folder")
    p.set_defaults(func=cmd_baseline)

    p = sub.add_parser("list", help="plants, cases, controllers and estimators")
    _import_option(p)
    p.set_defaults(func=cmd_list)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--plant", required=True, help="plant name (see `nmpcbench list`)")
        p.add_argument("--case", help="plant case (default: the plant's first case)")
        p.add_argument("--noise", choices=KINDS, default="gaussian")
        p.add_argument("--seed", type=_seed, default=0, help="run seed (>= 0)")
        p.add_argument("--set", action="append", metavar="KEY=VALUE",
                       help="controller parameter, or plant.KEY=VALUE for the plant; repeatable")
        _import_option(p)

    p = sub.add_parser("simulate", help="one closed-loop run, prints the criteria")
    common(p)
    p.add_argument("--controller", required=True)
    p.add_argument("--estimator", help="estimator of the controller (e.g. ekf, true)")
    p.add_argument("--duration", type=_positive,
                   help="simulated time in the plant's time unit")
    p.add_argument("--convention", choices=CONVENTIONS, default="sum")
    p.add_argument("--model", type=_model, metavar="METHOD[:SUBSTEPS[:SCHEME[:DEGREE]]]",
                   help="the controller's prediction model, e.g. rk4:2 or collocation:1:radau:2 "
                        "(default: the plant's own discretization; the true plant keeps the "
                        "scenario's)")
    p.add_argument("--plot", metavar="FILE.png", help="write the trajectories figure")
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("tune", help="tune controller parameters for minimum mean ISE on "
                       "held-out seeds (a study's tuning phase)")
    p.add_argument("controller")
    common(p)
    p.add_argument("--range", action="append", metavar="KEY=LOW:HIGH", type=_search_range,
                   help="search range of a parameter; repeatable (default: the controller's "
                        "tune_space)")
    p.add_argument("--metric", default="ISE", choices=TUNING_METRICS,
                   help="the mean criterion minimized, or success+C: failed seeds first, then C "
                        "(raced by default, --racing)")
    p.add_argument("--racing", action=argparse.BooleanOptionalAction, default=None,
                   help="race the candidates' seeds: a candidate stops once its failed seeds "
                        "exceed the best score, and the runs saved buy more candidates "
                        "(nmpcbench.study.tuning_race; [study.tuning] racing). Default: on "
                        "for a success+ metric, the only kind it accepts; --no-racing runs "
                        "every seed of every candidate")
    p.add_argument("--seeds", type=_count, default=3, help="seeds averaged per evaluation")
    p.add_argument("--first-seed", type=_seed, help="first evaluation seed: the runs use seeds "
                   "FIRST .. FIRST+SEEDS-1 (default 10000, apart from every shipped study's "
                   "seeds, so tuned parameters are not evaluated on the noise they were tuned "
                   "on); --seed seeds the optimizer")
    p.add_argument("--budget", type=_count, help="closed-loop runs in all (default: SEEDS x "
                   "POPSIZE x parameters x (MAXITER + 1), what differential evolution ran)")
    p.add_argument("--sampler", choices=SAMPLERS, default=DEFAULT_SAMPLER,
                   help="optimizer (nmpcbench.study.samplers); --seed seeds it")
    p.add_argument("--maxiter", type=_count, default=25, help="sets the default budget")
    p.add_argument("--popsize", type=_count, default=10, help="sets the default budget")
    p.add_argument("--workers", type=_count, default=1, help="local worker processes")
    p.set_defaults(func=cmd_tune)
    for p in sub.choices.values():  # --debug also after the subcommand
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the Python traceback of an error instead of one line")
    return ap


def _terminated(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _model(text: str) -> dict[str, Any]:
    """``--model rk4:2`` -> ``{"method": "rk4", "substeps": 2}``; ``--model
    collocation:1:radau:3`` -> ``{..., "scheme": "radau", "degree": 3}`` (validated)."""
    from nmpcbench.study.schema import model_choice

    method, *parts = text.split(":")
    try:
        if len(parts) > (3 if method == "collocation" else 1):
            raise ValueError("give METHOD[:SUBSTEPS] or collocation[:SUBSTEPS[:SCHEME[:DEGREE]]]")
        sub, scheme, degree = [*parts, "", "", ""][:3]
        choice: dict[str, Any] = {"method": method, "substeps": int(sub) if sub else 1}
        choice.update({"scheme": scheme} if scheme else {})
        choice.update({"degree": int(degree)} if degree else {})
        return model_choice(choice)
    except (ValueError, NmpcbenchError) as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def _import_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import MODULE first (it may register plugins, e.g. your plant); "
                        "repeatable")


def main(argv: list[str] | None = None) -> int:
    """The ``nmpcbench`` command. Exit codes: 0 done, 1 a check failed or an unexpected error,
    2 bad input (one line naming the input and the fix), 130 interrupted."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (a batch system, `kill`) unwinds like Ctrl-C: workers stop, records stay
        signal.signal(signal.SIGTERM, _terminated)
    np.set_printoptions(precision=4, suppress=True)
    try:
        registry.import_modules(getattr(args, "imports", ()), "--import")
        return args.func(args)
    except NmpcbenchError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a path the user gave: not a folder, not writable, full disk
        if args.debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}; check the path and its permissions",
              file=sys.stderr)
        return 2
    except Exception as exc:
        if args.debug:
            raise
        first = (str(exc).strip().splitlines() or [""])[0]
        print(f"error: unexpected {type(exc).__name__}: {first} (rerun with --debug for the "
              "traceback)", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\ninterrupted: every finished run is recorded; run the same command again to "
              "resume", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `nmpcbench table DIR | head`
        sys.stdout = open(os.devnull, "w")  # silence the flush at exit
        return 0


if __name__ == "__main__":
    sys.exit(main())
