"""One study pipeline: run (or resume) a study, summarize it, write every artifact.

``nmpcbench run STUDY`` and ``nb.run_study(STUDY, OUT)`` are this one function, so a study run
from Python leaves the same folder as one run from the command line:

1. load the study (a :class:`~nmpcbench.study.spec.Study`, a file, or a shipped study's name);
2. lock the results folder and check it (another study, other code, damaged records) before
   anything is printed or run (:mod:`nmpcbench.study.folder`, :func:`~.runner.preflight`);
3. execute the missing runs (:func:`nmpcbench.study.runner.run_study`: serial, processes or
   Dask), each recorded as it ends;
4. keep the study file as run (``study.toml``), summarize every record (``summary.json``),
   write the tables (``table.md``, ``table.tex``, ``table.csv``), the figures (unless
   ``plots=False``) and the study page (``index.html``);
5. return the folder as :class:`~nmpcbench.study.results.Results`.

Progress and the one-line reports go to ``log`` (standard error on the command line, silent
by default from Python); the caller prints the table if it wants to.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from nmpcbench.report.tables import FORMATS, render
from nmpcbench.study.config import read_text
from nmpcbench.study.default_check import default_warnings
from nmpcbench.study.folder import locked
from nmpcbench.study.load import load_study
from nmpcbench.study.results import Results
from nmpcbench.study.runner import check_options, load_records, load_study_dir, preflight
from nmpcbench.study.runner import run_study as execute
from nmpcbench.study.shipped import resolve_study
from nmpcbench.study.spec import Study
from nmpcbench.study.summary import Summary, summarize, write_summary


def write_tables(out: Path, summary: Summary) -> None:
    """``summary.json`` and the tables in every format of :data:`FORMATS`."""
    write_summary(out, summary)
    for fmt in FORMATS:
        (out / f"table.{fmt}").write_text(render(summary, fmt))


def run_study(study: Study | str | Path, out: str | Path | None = None, *,
              workers: int | None = None, scheduler: str | None = None,
              progress: bool = False, other_code: str = "refuse", overwrite: bool = False,
              repair: bool = False, plots: bool = True, runs: int | None = None,
              seed: int | None = None, force: bool = False,
              log: Callable[[str], None] | None = None) -> Results:
    """Run (or resume) ``study`` into ``out`` and write every artifact (module docstring).

    Args:
        study: a :class:`Study`, a study file's path, or a shipped study's name (``"quick"``).
        out: the results folder (default ``results/<study name>``); resumed when it holds
            records of the same runs made on the same evaluation path.
        workers: local processes (default: all cores); ``scheduler``: a Dask scheduler.
        progress: a progress bar on standard error.
        other_code: records made by other code or another evaluation path: ``"refuse"``
            (default), ``"rerun"`` them or ``"accept"`` them.
        overwrite: replace another study's results in ``out``; ``repair``: re-run the
            damaged records.
        plots: write the study's figures (``out/figures``).
        runs, seed, force: as in :func:`~nmpcbench.study.load.load_study` (file or name).
        log: receives the pipeline's one-line reports (none by default).
    """
    # imported here: the page's figure module selects matplotlib's Agg backend, which must not
    # happen to a notebook that only looks up nb.run_study
    from nmpcbench.report.html import STUDY_COPY, write_page

    say = log or (lambda _line: None)
    if isinstance(study, Study):
        text = _study_text(study)
    else:
        path = resolve_study(study)
        study = load_study(path, runs=runs, seed=seed, force=force)
        text = read_text(path, force)  # as loaded: the file may change during the runs
    check_options(workers, other_code)
    out = Path(out) if out is not None else Path("results") / study.name
    with locked(out):  # the runs and the artifacts: no other run writes this folder meanwhile
        if not overwrite:  # refuse the folder before saying anything else
            preflight(study, out, other_code=other_code, repair=repair)
        n = sum(len(v.controllers) for v in study.variants) * study.runs
        say(f"study {study.name!r}: {len(study.variants)} comparisons, {n} runs -> {out}")
        res = execute(study, out, workers=workers, scheduler=scheduler, progress=progress,
                      other_code=other_code, overwrite=overwrite, repair=repair)
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(res.outcomes.items())) or "-"
        say(f"{res.executed} runs in {res.wall_s:.1f} s on {res.executor} ({res.resumed} "
            f"already recorded{f', {res.stale} stale re-run' if res.stale else ''}, records "
            f"written in {res.write_s:.2f} s); outcomes: {outcomes}")
        (out / STUDY_COPY).write_text(text)
        if study.tuning is not None:  # as run: with the tuned parameters
            study = load_study_dir(out)
        records = load_records(out, study)
        summary = summarize(study, records)
        for line in default_warnings(records):  # defaults that do not suit the plant
            say(line)
        write_tables(out, summary)
        if plots:
            from nmpcbench.report.study_figures import plot_study

            figs = plot_study(out, study, records, summary=summary)
            say(f"{len(figs)} figure files in {out / 'figures'}")
        page = write_page(out, study, records, summary)
        say(f"tables: {out}/table.{{md,tex,csv}}, summary: {out}/summary.json, page: {page}")
    return Results(out, study, tuple(records), summary, res)


def _study_text(study: Study) -> str:
    """What ``study.toml`` keeps for a study built in Python: its file, or its JSON form."""
    import json

    if study.path and Path(study.path).is_file():
        return Path(study.path).read_text()
    return "# built in Python; its JSON form:\n# " + json.dumps(
        study.to_json(), default=str).replace("\n", "\n# ") + "\n"
