"""How well a tuned cell's score on its tuning seeds predicts its evaluation (for
studies/recorded/benchmarks_tuned_report.md).

    python studies/analysis/tuning_generalization.py STUDY.toml RESULTS [--workers 2] \
        [--out studies/recorded/benchmarks_tuned_success_generalization.md]

Per tuned cell of the results folder: the chosen candidate's failed tuning seeds (the integer
part of a ``success+`` metric's value in ``tuned.toml``), the untuned parameters' failed
tuning seeds (re-run here on the same seeds: the search's first candidate when they lie in
the space), and the chosen candidate's success on the evaluation seeds (the study's runs).
A candidate that passed every tuning seed and fails most evaluation seeds was chosen by the
tuning seeds' luck, not by a lasting property.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import nmpcbench as nb
from nmpcbench.study.runner import cell_run
from nmpcbench.study.tuning import TUNED_FILE, cell_dims, evaluator, read_tuned, untuned_point
from nmpcbench.study.tuning_metric import failed_seeds, success_aware


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study")
    ap.add_argument("results", type=Path)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    study = nb.load_study(a.study)
    t = study.tuning
    if t is None or not success_aware(t.metric):
        raise SystemExit(f"{a.study}: needs a success+ tuning metric")
    kept = read_tuned(a.results / TUNED_FILE)
    runs = nb.load_results(a.results).runs
    lines = [f"Tuning seeds {t.seeds_text()} ({len(t.seeds)} per candidate), metric "
             f"{t.metric}; evaluation seeds {study.seed}-{study.seed + study.runs - 1}.", "",
             "| case | controller | chosen: failed tuning seeds | untuned: failed tuning seeds "
             "| chosen: evaluation success |", "|---|---|---|---|---|"]
    with evaluator(a.workers) as evaluate:
        for v in study.variants:
            for lab in v.controllers:
                if (v.label, lab) not in kept:
                    continue
                x = kept[(v.label, lab)][1]
                start = untuned_point(study, v, lab, cell_dims(study, lab))
                if start is None:
                    untuned = "not in the space"
                else:
                    res = evaluate([cell_run(study, v, lab, s, 0, start) for s in t.seeds])
                    untuned = f"{sum(r.get('outcome') != 'success' for r in res)}/{len(t.seeds)}"
                r = runs[(runs.variant == v.label) & (runs.controller == lab)]
                ok = int((r.outcome == "success").sum())
                lines.append(f"| {v.label} | {lab} | {failed_seeds(x.value)}/{len(t.seeds)} | "
                             f"{untuned} | {ok}/{len(r)} |")
                print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if a.out:
        a.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
