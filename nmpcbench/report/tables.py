"""The comparison tables of a study :class:`~nmpcbench.study.summary.Summary`: Markdown, LaTeX
and CSV.

Per comparison, three kinds of table (Markdown and LaTeX):

1. *means*: per controller the runs as ``finite/recorded of expected``, the success rate with
   its count, the failures by kind, mean ± std (ddof 1) of ISE, IAE, ITSE, ITAE, of the
   estimation RMSE of each state no output measures, of the effort (deviation from the
   steady-state input) and the absolute effort, of the smoothness, of the step-response
   quantities (per run the maximum settling time, overshoot and rise time over its set-point
   steps, where some run has a step), the runs that never settled (``unsettled n``), and
   the compute time per step (median, p95). Below a controller the study maps to a row of the
   paper, that row's values; rows of the paper with no counterpart follow at the end;
2. *medians*: median [Q1, Q3] of the same quantities over the same runs (a heavy tail, such as
   a few runs that quench, shows here as a mean far from its median);
3. *paired differences*, one table per reference controller of the study: ``controller −
   reference`` of each criterion over the seeds where both runs count, mean [CI];
4. *constraints*, only where the plant has constraints: per controller the runs failed by a
   hard constraint and, per constraint, the maximum violation (mean ± std, in the constraint's
   unit) with the mean number of samples in violation. The means and medians tables then
   carry two columns more: samples in violation of any constraint, and the summed integral of
   the violations relative to each constraint's scale (:mod:`nmpcbench.core.constraints`).

Every format prints the same :class:`Block` s, built once per comparison by :func:`blocks` (the
study page, :mod:`nmpcbench.report.html`, too), so the formats cannot disagree on a cell.

``—`` marks a statistic that is undefined: no finite run, or a spread or quartile from fewer
than two. Captions say what every number is. The CSV is the machine-readable form: one row per
controller (``kind = ours``), per paper row (``paper``) and per paired difference
(``difference``), every statistic in its own column (``nan`` where undefined, empty where a
column does not apply to the row's kind).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from nmpcbench.core.metrics import CRITERIA, quantities
from nmpcbench.study.statistics import Difference, Stat
from nmpcbench.study.summary import Cell, Comparison, PairedRow, PaperRow, Summary

FORMATS = ("md", "tex", "csv")


def _num(x: float | None, digits: int = 4) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x:.{digits}g}"


def _pm(s: Stat) -> str:
    return "—" if s.n == 0 else f"{_num(s.mean)} ± {_num(s.std, 2)}"


def _med(s: Stat) -> str:
    if s.n == 0:
        return "—"
    quart = "—" if s.n < 2 else f"{_num(s.q1, 3)}, {_num(s.q3, 3)}"
    return f"{_num(s.median)} [{quart}]"


def _failures(c: Cell) -> str:
    return ", ".join(f"{k} {v}" for k, v in c.outcomes.items() if k != "success") or "none"


def _success(c: Cell) -> str:
    if not c.recorded:
        return "—"
    return f"{100 * c.success_rate:.0f} % ({c.outcomes.get('success', 0)}/{c.recorded})"


def _diff(d: Difference, min_pairs: int) -> str:
    if d.n == 0:
        return "—"
    if d.method == "too few pairs":
        return f"{_num(d.mean)} (n = {d.n} < {min_pairs})"
    star = "*" if d.significant else ""
    if d.method == "constant":
        return f"{_num(d.mean)} (all equal){star}"
    mark = "†" if d.method == "percentile" else ""
    return f"{_num(d.mean)} [{_num(d.lo, 3)}, {_num(d.hi, 3)}]{star}{mark}"


def _quantities(comp: Comparison) -> list[tuple[str, str]]:
    """(quantity key for Cell.stat, column title) of the statistics tables."""
    units = sorted(set(comp.input_units))
    u2 = "" if len(units) != 1 else f" [{units[0]}²]" if units[0].isalnum() else \
        f" [({units[0]})²]"
    cols = [(k, k) for k in CRITERIA]
    cols += [(f"rmse_{comp.state_names[i]}",
              f"RMSE {comp.state_names[i]} [{comp.state_units[i]}]") for i in comp.unmeasured]
    cols += [("effort", f"effort{u2}"), ("effort_abs", f"effort abs{u2}"),
             ("smoothness", f"smoothness{u2}")]
    if _has_steps(comp):
        tu = f" [{comp.time_unit}]" if comp.time_unit else ""
        cols += [("settling_time", f"settling{tu}"), ("overshoot_pct", "overshoot [%]"),
                 ("rise_time", f"rise{tu}")]
    if comp.constraints:
        cols += [("viol_steps", "viol. steps"), ("viol_integral", "viol. integral (rel.)")]
    return cols


def _has_steps(comp: Comparison) -> bool:
    """Whether some counted run of the comparison has a set-point step."""
    return any(c.stepped for c in comp.cells)


def _unsettled(c: Cell) -> str:
    return f"{c.unsettled}/{c.stepped}" if c.stepped else "—"


def _success_text(s: Summary, comp: Comparison) -> str:
    """What the success test checked, with the preview every controller was shown."""
    text = ("Success: within the band from a settling allowance of "
            f"{100 * comp.allowance:.0f} % of each set-point plateau until its end")
    if comp.preview:
        when = (f" = {_num(comp.preview * comp.dt, 3)} {comp.time_unit}"
                if math.isfinite(comp.dt) else "")
        text += (f" or, before a switch, until the preview window of {comp.preview} samples"
                 f"{when} (every controller is shown the reference {comp.preview} samples "
                 "ahead), inside which it must stay between the two set points widened by the "
                 "band")
    else:
        text += " (no preview declared: each controller sees the reference as far as its "
        text += "horizon reaches)"
    text += ", and no hard constraint violated; of the recorded runs."
    if _has_steps(comp):
        text += (" Per run, over its set-point steps (each switch, and the initial approach "
                 "when it starts outside the band): the largest settling time (to stay within "
                 "the band until the next switch's preview window), overshoot (% of the step, "
                 "beyond the new set point) and 10-90 % rise time; unsettled n: runs with a "
                 "step that never settled (no settling time), of the finite runs with a step.")
    return text


def _runs(c: Cell) -> str:
    return f"{c.finite}/{c.recorded} of {c.expected}"


# ----------------------------------------------------------------------------- captions
def _criteria_text(s: Summary, comp: Comparison) -> str:
    if s.convention == "sum":
        crit = "ISE = Σ e², IAE = Σ |e|, ITSE = Σ t e², ITAE = Σ t |e| over the samples"
    else:
        crit = ("ISE = ∫ e² dt, IAE = ∫ |e| dt, ITSE = ∫ t e² dt, ITAE = ∫ t |e| dt "
                "(rectangle rule)")
    step = "Σ" if s.convention == "sum" else "dt Σ"
    return (f"Convention '{s.convention}': {crit}; error e in {comp.report_unit}, t in "
            f"{comp.time_unit}. Effort = {step} |u_k − u_ss(r_k)|² (u_ss: the model's "
            f"steady-state input of the set point in force), effort abs = {step} |u_k|², "
            f"smoothness = {step} |u_k − u_k−1|² "
            f"(inputs in {', '.join(comp.input_units) or 'their units'}).")


def caption(s: Summary, comp: Comparison) -> str:
    """Caption of the means table of ``comp``."""
    first, last = s.seed, s.seed + s.runs - 1
    return (f"{comp.label}: {comp.plant} ({comp.case or 'default'}, {comp.noise} noise), "
            f"{s.runs} paired runs expected per controller (seeds {first}..{last}). Runs: "
            "finite/recorded of expected; a run is finite when it neither diverged nor "
            "errored and its four criteria are finite: only those enter any statistic. "
            "Mean ± std (ddof 1) over the finite runs; — where undefined (no finite run, or a "
            f"std from one). {_success_text(s, comp)} {_criteria_text(s, comp)} Time: per "
            "control step, median and p95 over all steps, ms (this machine)."
            + resolved_caption(comp) + tuning_caption(s, comp))


def resolved_caption(comp: Comparison) -> str:
    """`` Automatic settings as resolved: MPPI: feedback lqr, horizon 22; ...`` (empty where
    no cell resolved one): what ran where a label does not say it."""
    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    cells = [f"{c.controller}: " + ", ".join(f"{k} {fmt(v)}" for k, v in c.resolved.items())
             for c in comp.cells if c.resolved]
    return f" Automatic settings as resolved: {'; '.join(cells)}." if cells else ""


def tuning_caption(s: Summary, comp: Comparison) -> str:
    """`` Tuned on seeds 10000-10009, budget 200 runs ...: PID: kp = ...`` (empty without
    tuning)."""
    from nmpcbench.study.tuning_metric import describe

    tuned = [c for c in comp.cells if c.tuned]
    if s.tuning is None or not tuned:
        return ""
    t = s.tuning

    def fmt(v: object) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    def tried(c: Cell) -> str:  # racing: each cell tried its own number of candidates
        if not t.racing or c.tuned_candidates is None:
            return ""
        return f" ({c.tuned_candidates} candidates, {c.tuned_pruned_runs} runs pruned)"

    cells = "; ".join(f"{c.controller}{tried(c)}: " + ", ".join(f"{k} = {fmt(v)}"
                                                                for k, v in c.tuned.items())
                      for c in tuned)
    how = (f"raced: a candidate stops once its failed seeds exceed the best score, the runs "
           f"saved buy more candidates, {describe(t.metric)}" if t.racing else
           f"{t.candidates} candidates, {describe(t.metric)}")
    return (f" Tuned on seeds {t.seeds_text()}, budget {t.budget} runs per controller "
            f"({how}, sampler {t.sampler}): {cells}.")


def median_caption(s: Summary, comp: Comparison) -> str:
    return (f"{comp.label}: median [Q1, Q3] (linear quantiles) over the same finite runs as "
            "the means; — where undefined (quartiles from fewer than two runs). A mean far "
            "from its median marks a heavy tail.")


def paired_caption(s: Summary, comp: Comparison, reference: str) -> str:
    level = f"{s.confidence:.0%}"
    return (f"{comp.label}: paired differences controller − {reference} (run i of both saw "
            f"the same plant noise) over the seeds where both runs are finite; mean [{level} "
            f"BCa bootstrap CI of the mean] (scipy.stats.bootstrap, paired, {s.bootstrap} "
            "resamples, seeded from the study seed). * : the interval excludes 0; † : "
            "percentile interval (BCa undefined); (all equal): every pair differs by the same "
            f"amount. No interval from fewer than {s.min_pairs} pairs: below that a nominal "
            "95 % interval of a skewed mean covers clearly less (measured: "
            "benchmarks/bootstrap_coverage.py).")


# ----------------------------------------------------------------------------- table bodies
def _mean_rows(comp: Comparison) -> tuple[list[str], list[list[str]], list[int]]:
    """Header, body rows and the indices of paper rows (for styling)."""
    qs = _quantities(comp)
    steps = _has_steps(comp)
    head = (["controller", "runs", "success", "failures"] + [t for _, t in qs]
            + (["unsettled n"] if steps else []) + ["t med [ms]", "t p95 [ms]"])
    body: list[list[str]] = []
    paper_idx: list[int] = []
    tail = [""] * (len(qs) - len(CRITERIA) + 2 + steps)

    def paper(name: str, values: dict[str, float]) -> None:
        paper_idx.append(len(body))
        body.append([f"  paper: {name}", "", "", ""] + [_num(values.get(k)) for k in CRITERIA]
                    + tail)

    rows = {p.name: p for p in comp.paper}
    for c in comp.cells:
        body.append([c.controller, _runs(c), _success(c), _failures(c)]
                    + [_pm(c.stat(q)) for q, _ in qs] + ([_unsettled(c)] if steps else [])
                    + [_num(c.time_median_ms, 3), _num(c.time_p95_ms, 3)])
        if c.paper in rows:
            paper(c.paper, rows[c.paper].values)
    for p in comp.paper:
        if p.ours is None:
            paper(p.name, p.values)
    return head, body, paper_idx


def _median_rows(comp: Comparison) -> tuple[list[str], list[list[str]]]:
    qs = _quantities(comp)
    head = ["controller (median [Q1, Q3])", "runs"] + [t for _, t in qs]
    return head, [[c.controller, _runs(c)] + [_med(c.stat(q)) for q, _ in qs]
                  for c in comp.cells]


def _paired_rows(s: Summary, comp: Comparison, ref: str) -> tuple[list[str], list[list[str]]]:
    level = f"{s.confidence:.0%}"
    block = next(b for b in comp.paired if b.reference == ref)
    head = [f"controller − {ref}", "pairs"] + [f"Δ{k} [{level} CI]" for k in CRITERIA]
    body = [[r.controller, str(r.differences[CRITERIA[0]].n)]
            + [_diff(r.differences[k], s.min_pairs) for k in CRITERIA] for r in block.rows]
    return head, body


# ----------------------------------------------------------------------------- blocks
@dataclass(frozen=True)
class Block:
    """One table of a comparison, as every format prints it.

    Attributes:
        kind: ``"means"``, ``"medians"``, ``"constraints"`` (violations, where the plant
            declares constraints) or ``"paired"``.
        caption: what every number of the table is.
        head, body: the column titles and the rows, as text (``—`` where undefined).
        paper_rows: indices of the body rows that hold the paper's values (set apart).
        reference: the reference controller of a ``paired`` table (else None).
    """

    kind: str
    caption: str
    head: tuple[str, ...]
    body: tuple[tuple[str, ...], ...]
    paper_rows: frozenset[int] = frozenset()
    reference: str | None = None


def blocks(s: Summary, comp: Comparison) -> list[Block]:
    """The tables of ``comp`` in print order: means, medians, the constraint violations (where
    the plant has constraints), then one table of paired differences per reference present in
    the comparison."""
    head, body, paper_idx = _mean_rows(comp)
    mh, mb = _median_rows(comp)
    out = [Block("means", caption(s, comp), tuple(head), tuple(map(tuple, body)),
                 frozenset(paper_idx)),
           Block("medians", median_caption(s, comp), tuple(mh), tuple(map(tuple, mb)))]
    if comp.constraints:
        ch, cb = _constraint_rows(comp)
        out.append(Block("constraints", constraint_caption(s, comp), tuple(ch),
                         tuple(map(tuple, cb))))
    for block in comp.paired:
        if block.rows:
            dh, db = _paired_rows(s, comp, block.reference)
            out.append(Block("paired", paired_caption(s, comp, block.reference), tuple(dh),
                             tuple(map(tuple, db)), reference=block.reference))
    return out


def constraint_caption(s: Summary, comp: Comparison) -> str:
    step = "Σ_k v_k" if s.convention == "sum" else "dt Σ_k v_k"
    return (f"{comp.label}: constraint violations over the same finite runs as the means. "
            "Hard failures: runs in which a hard constraint was violated at some sample (the "
            "outcome 'constraint', of the recorded runs). Per constraint: the largest "
            "violation v = max(0, lower − z, z − upper) of a run, mean ± std, in the "
            "constraint's unit, and in parentheses the mean number of samples in violation "
            "(of the K+1 samples, the initial state included); v on the true state and the "
            "true noise-free output. In the means table, 'viol. steps' counts the samples "
            "where any constraint is violated and 'viol. integral (rel.)' sums "
            f"{step} / scale over the constraints.")


def _constraint_rows(comp: Comparison) -> tuple[list[str], list[list[str]]]:
    cons = [v for v in comp.constraints if v.key != "all"]
    head = ["controller", "runs", "hard failures"] + [
        f"{v.label} max" + (f" [{v.unit}]" if v.unit else "") for v in cons]
    body = []
    for c in comp.cells:
        by_key = {v.key: v for v in c.violations}
        row = [c.controller, _runs(c),
               f"{c.outcomes.get('constraint', 0)}/{c.recorded}" if c.recorded else "—"]
        for v in cons:
            got = by_key.get(v.key)
            if got is None or got.max.n == 0:
                row.append("—")
            else:
                row.append(f"{_pm(got.max)} ({_num(got.steps.mean, 3)})")
        body.append(row)
    return head, body


def info_notes(comp: Comparison) -> list[str]:
    """Step-info keys that took more than one value (solver failures, fallbacks, ...), one
    note per controller."""
    notes = []
    for c in comp.cells:
        parts = [f"{key} " + ", ".join(f"{v} {n}" for v, n in counts.items())
                 for key, counts in c.info_counts.items() if len(counts) > 1]
        if parts:
            notes.append(f"{c.controller}: " + "; ".join(parts))
    return notes


INFO_TITLE = "Per-step info (counts over all steps of all runs): "


# ----------------------------------------------------------------------------- formats
def markdown(s: Summary) -> str:
    """The comparison tables as GitHub Markdown."""
    out = [f"# Study `{s.study}`", ""]
    if s.description:
        out += [s.description, ""]
    for comp in s.comparisons:
        out += [f"## {comp.label}", ""]
        for b in blocks(s, comp):
            out += [_md_table(b.head, b.body), "", f"*{b.caption}*", ""]
            notes = info_notes(comp) if b.kind == "medians" else []
            if notes:
                out += [INFO_TITLE + "; ".join(notes), ""]
    return "\n".join(out)


def _md_table(head: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    esc = [[c.replace("|", "\\|") for c in row] for row in [head, *body]]
    widths = [max(len(row[i]) for row in esc) for i in range(len(head))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |"
             for row in esc]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


_TEX = str.maketrans({"&": r"\&", "%": r"\%", "_": r"\_", "#": r"\#", "±": r"$\pm$",
                      "—": "--", "Δ": r"$\Delta$", "−": "$-$", "Σ": r"$\sum$", "∫": r"$\int$",
                      "²": r"$^2$", "†": r"$^\dagger$", "|": r"$|$",
                      "≤": r"$\le$", "≥": r"$\ge$"})


def _tex_table(cap: str, head: Sequence[str], body: Sequence[Sequence[str]],
               italic: frozenset[int] = frozenset()) -> list[str]:
    out = [r"\begin{table}[htbp]", r"\centering", r"\scriptsize",
           rf"\caption{{{cap.translate(_TEX)}}}",
           r"\begin{tabular}{l" + "r" * (len(head) - 1) + "}", r"\toprule",
           " & ".join(h.translate(_TEX) for h in head) + r" \\", r"\midrule"]
    for i, row in enumerate(body):
        cells = [c.strip().translate(_TEX) for c in row]
        if i in italic:
            cells = [rf"\textit{{{c}}}" if c else c for c in cells]
        out.append(" & ".join(cells) + r" \\")
    return [*out, r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]


def latex(s: Summary) -> str:
    """The comparison tables as LaTeX (booktabs): means, medians and one table per reference's
    paired differences, for each comparison."""
    out = [f"% study {s.study}: generated by nmpcbench table --format tex"]
    for comp in s.comparisons:
        for b in blocks(s, comp):
            out += _tex_table(b.caption, b.head, b.body, b.paper_rows)
    return "\n".join(out)


def _f(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else "nan"


def csv_table(s: Summary) -> str:
    """Every statistic of the summary, one row per controller, paper row and paired
    difference (see the module docstring)."""
    states = list(dict.fromkeys(nm for comp in s.comparisons for nm in comp.state_names))
    keys = list(dict.fromkeys(v.key for comp in s.comparisons for v in comp.constraints))
    columns = quantities(states, keys)
    buf = io.StringIO()
    wr = csv.DictWriter(buf, _csv_fields(columns), lineterminator="\n")
    wr.writeheader()
    for comp in s.comparisons:
        base = _csv_base(s, comp)
        wr.writerows(_csv_cell(base, c, columns) for c in comp.cells)
        wr.writerows(_csv_paper(base, p) for p in comp.paper)
        wr.writerows(_csv_difference(base, block.reference, r)
                     for block in comp.paired for r in block.rows)
    return buf.getvalue()


def _csv_fields(columns: Sequence[str]) -> list[str]:
    """The CSV's header: the cell's facts, six statistics per quantity (and the paired
    interval's for the criteria), the times."""
    fields = ["comparison", "kind", "controller", "reference", "paper", "convention", "unit",
              "time_unit", "allowance", "preview", "expected", "recorded", "finite",
              "success_rate", "outcomes", "stepped", "unsettled"]
    for q in columns:
        fields += [f"{q}_{x}" for x in ("n", "mean", "std", "median", "q1", "q3")]
        if q in CRITERIA:
            fields += [f"{q}_lo", f"{q}_hi", f"{q}_method", f"{q}_significant"]
    return [*fields, "time_median_ms", "time_p95_ms", "run_wall_s"]


def _csv_base(s: Summary, comp: Comparison) -> dict[str, Any]:
    """The columns every row of comparison ``comp`` shares."""
    return {"comparison": comp.label, "convention": s.convention,
            "unit": comp.report_unit, "time_unit": comp.time_unit,
            "allowance": _f(comp.allowance),
            "preview": "" if comp.preview is None else comp.preview}


def _csv_cell(base: dict[str, Any], c: Cell, columns: Sequence[str]) -> dict[str, Any]:
    """The row of one controller (``kind = ours``): its counts, times and the statistics of
    every quantity it has."""
    row = {**base, "kind": "ours", "controller": c.controller, "paper": c.paper or "",
           "expected": c.expected, "recorded": c.recorded, "finite": c.finite,
           "success_rate": _f(c.success_rate),
           "outcomes": ";".join(f"{k}={v}" for k, v in c.outcomes.items()),
           "stepped": c.stepped, "unsettled": c.unsettled,
           "time_median_ms": _f(c.time_median_ms), "time_p95_ms": _f(c.time_p95_ms),
           "run_wall_s": _f(c.wall_time_s)}
    for q in columns:
        try:
            st = c.stat(q)
        except KeyError:
            continue
        row.update({f"{q}_n": st.n, f"{q}_mean": _f(st.mean), f"{q}_std": _f(st.std),
                    f"{q}_median": _f(st.median), f"{q}_q1": _f(st.q1),
                    f"{q}_q3": _f(st.q3)})
    return row


def _csv_paper(base: dict[str, Any], p: PaperRow) -> dict[str, Any]:
    """The row of one of the paper's controllers (``kind = paper``): its reported means."""
    return {**base, "kind": "paper", "controller": p.name, "paper": p.ours or "",
            **{f"{k}_mean": _f(p.values[k]) for k in CRITERIA if k in p.values}}


def _csv_difference(base: dict[str, Any], reference: str, r: PairedRow) -> dict[str, Any]:
    """The row of one controller's paired differences from ``reference``."""
    row = {**base, "kind": "difference", "controller": r.controller, "reference": reference}
    for k, d in r.differences.items():
        row.update({f"{k}_n": d.n, f"{k}_mean": _f(d.mean), f"{k}_median": _f(d.median),
                    f"{k}_lo": _f(d.lo), f"{k}_hi": _f(d.hi), f"{k}_method": d.method,
                    f"{k}_significant": d.significant})
    return row


def render(s: Summary, fmt: str = "md") -> str:
    """The tables in ``fmt`` (``md``, ``tex`` or ``csv``; ``terminal``: the 120-column summary
    of :mod:`nmpcbench.report.terminal`)."""
    if fmt == "terminal":
        from nmpcbench.report.terminal import terminal

        return terminal(s)
    return {"md": markdown, "tex": latex, "csv": csv_table}[fmt](s)
