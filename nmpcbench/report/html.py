"""The study page: ``DIR/index.html``, one self-contained HTML file to share a results folder.

It opens in a browser from disk, with no server and no network: no script, no external file
(stylesheet inline, figures embedded as base64 ``data:`` URIs). In order:

1. the study: name, description, runs and seeds, convention, references, runs recorded and
   their outcomes;
2. per comparison, the tables of ``table.md`` (means with the paper's rows, medians, paired
   differences per reference, per-step info notes), built from the same
   :class:`~nmpcbench.report.tables.Block` s as every table format, each with its caption;
   then the comparison's figures (``DIR/figures``, :func:`~.study_figures.figure_files`);
3. the study-wide figures (compute time);
4. the study file as run (``DIR/study.toml``, the copy ``nmpcbench run`` keeps; else the
   file at the study's path, marked as read later), with the values the command line
   overrode, and the validated study (``study.json``);
5. the code and the machine of the runs, from the records' provenance
   (:mod:`nmpcbench.study.provenance`): nmpcbench version, source hash, commit, casadi, numpy,
   python, compiler and flags, evaluation path, platform, CPU; a key on which runs differ
   lists every value with its count of runs.

Every text (labels may hold ``<`` or ``&``) is escaped. The page carries no time stamp: the
same folder gives the same page. A print style sheet drops the navigation and keeps tables
and figures whole on a page.
"""

from __future__ import annotations

import base64
import html
import json
import tomllib
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import nmpcbench
from nmpcbench.report.study_figures import figure_files
from nmpcbench.report.tables import INFO_TITLE, Block, blocks, info_notes
from nmpcbench.study.config import Study
from nmpcbench.study.summary import Summary

PAGE = "index.html"
STUDY_COPY = "study.toml"  # the study file as run, kept in the results folder
PNG = b"\x89PNG\r\n\x1a\n"

#: provenance keys in the order the page lists them, with their titles
PROVENANCE = (("version", "nmpcbench version"), ("source_hash", "source hash"),
              ("commit", "git commit"), ("commit_dirty", "files differ from the commit"),
              ("casadi", "casadi"), ("numpy", "numpy"), ("python", "python"),
              ("compiler", "C compiler"), ("cflags", "NMPCBENCH_CFLAGS"),
              ("eval_path", "evaluation path asked (NMPCBENCH_EVAL_PATH)"),
              ("machine", "machine"), ("platform", "platform"), ("cpu", "CPU"),
              ("cores", "cores"))

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;max-width:96em;margin:1.5em auto;
 padding:0 1em;line-height:1.4;color:#1a1a1a}
h1{font-size:1.6em;margin-bottom:.2em} h2{margin-top:2em;border-bottom:1px solid #bbb}
h3{font-size:1em;margin:1.4em 0 .3em}
nav ol{font-size:.9em}
dl.facts{display:grid;grid-template-columns:max-content auto;gap:.1em 1em;font-size:.9em}
dl.facts dt{font-weight:600} dl.facts dd{margin:0}
.scroll{overflow-x:auto}
table{border-collapse:collapse;font-size:.82em;margin:.4em 0}
th,td{padding:.2em .55em;text-align:right;white-space:nowrap;border-bottom:1px solid #ddd}
th:first-child,td:first-child{text-align:left}
thead th{border-bottom:2px solid #444;vertical-align:bottom}
tr.paper td{font-style:italic;color:#555;background:#f7f7f2}
p.caption,figcaption{font-size:.8em;color:#444;max-width:70em;margin:.2em 0 1em}
.figs{display:flex;flex-wrap:wrap;gap:1em}
.figs figure{margin:0;flex:1 1 28em;max-width:46em}
img{max-width:100%;height:auto}
pre{background:#f5f5f5;padding:.7em;overflow-x:auto;font-size:.8em}
.note{font-size:.85em;color:#444}
@media print{body{max-width:none;margin:0;font-size:10pt} nav{display:none}
 .scroll{overflow:visible} table,figure,pre{break-inside:avoid} pre{white-space:pre-wrap}
 h2{break-before:page} .figs figure{max-width:100%}}
"""


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


# ----------------------------------------------------------------------------- pieces
def table_html(block: Block) -> str:
    """A :class:`~.tables.Block` as an HTML table (paper rows with class ``paper``) and its
    caption below it."""
    head = "".join(f"<th scope=\"col\">{_e(h)}</th>" for h in block.head)
    rows = []
    for i, row in enumerate(block.body):
        cls = ' class="paper"' if i in block.paper_rows else ""
        cells = [_e(c.strip()) for c in row]
        rows.append(f"<tr{cls}><th scope=\"row\">{cells[0]}</th>"
                    + "".join(f"<td>{c}</td>" for c in cells[1:]) + "</tr>")
    ref = f' data-reference="{_e(block.reference)}"' if block.reference else ""
    return (f'<div class="scroll"><table class="{block.kind}"{ref}><thead><tr>{head}</tr>'
            f"</thead><tbody>{''.join(rows)}</tbody></table></div>\n"
            f'<p class="caption">{_e(block.caption)}</p>')


def png_data_uri(path: Path) -> str | None:
    """``data:image/png;base64,...`` of a PNG file (None if it is not one)."""
    data = Path(path).read_bytes()
    if not data.startswith(PNG):
        return None
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _figures(out: Path, paths: Iterable[Path]) -> str:
    items = []
    for p in paths:
        uri = png_data_uri(p)
        if uri is None:
            continue
        name = p.relative_to(out).as_posix() if p.is_relative_to(out) else p.name
        items.append(f'<figure><img src="{uri}" alt="{_e(name)}">'
                     f"<figcaption>{_e(name)}</figcaption></figure>")
    return f'<div class="figs">{"".join(items)}</div>' if items else ""


def _facts(pairs: Sequence[tuple[str, Any]]) -> str:
    return ('<dl class="facts">' + "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in pairs)
            + "</dl>")


def _study_facts(s: Summary, records: Sequence[dict[str, Any]]) -> str:
    expected = s.runs * sum(len(c.cells) for c in s.comparisons)
    outcomes = Counter(r.get("outcome", "?") for r in records)
    wall = sum(float(r.get("wall_time_s") or 0.0) for r in records)
    return _facts([
        ("comparisons", len(s.comparisons)),
        ("runs per cell", f"{s.runs} (seeds {s.seed}..{s.seed + s.runs - 1}, paired: run i of "
                          "every controller sees the same plant noise)"),
        ("runs recorded", f"{len(records)} of {expected}"),
        ("outcomes", ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())) or "none"),
        ("criteria", f"convention '{s.convention}'"),
        ("paired differences to", ", ".join(s.references) or "none"),
        ("success", _success_fact(s)),
        ("run time", f"{wall:.1f} s summed over the runs (wall time per run, this machine)"),
    ])


def _success_fact(s: Summary) -> str:
    """The success test of the study's comparisons in one line (each caption says it in full)."""
    kinds = sorted({(c.allowance, c.preview or 0) for c in s.comparisons})
    parts = [f"from {100 * a:.0f} % of each set-point plateau" + (
        f", preview {p} samples before a switch" if p else ", no preview") for a, p in kinds]
    return "within the band " + "; ".join(parts or ["(no comparison)"])


def _comparison(s: Summary, comp, index: int, figs: Sequence[Path], out: Path) -> str:
    parts = [f'<section id="comparison-{index}"><h2>{_e(comp.label)}</h2>',
             f'<p class="note">{_e(comp.plant)} ({_e(comp.case or "default")}, '
             f'{_e(comp.noise)} noise); criteria in {_e(comp.report_unit)}, time in '
             f"{_e(comp.time_unit)}"
             + (f"; paper values from {_e(comp.paper_source)}" if comp.paper_source else "")
             + "</p>"]
    titles = {"means": "Means", "medians": "Medians", "constraints": "Constraint violations",
              "paired": "Paired differences to "}
    for b in blocks(s, comp):
        parts.append(f"<h3>{_e(titles[b.kind] + (b.reference or ''))}</h3>")
        parts.append(table_html(b))
        notes = info_notes(comp) if b.kind == "medians" else []
        if notes:
            parts.append(f'<p class="note">{_e(INFO_TITLE + "; ".join(notes))}</p>')
    if figs:
        parts.append("<h3>Figures</h3>" + _figures(out, figs))
    return "\n".join([*parts, "</section>"])


def _study_text(out: Path, study: Study) -> tuple[str | None, str]:
    """(text of the study file, where it came from)."""
    copy = out / STUDY_COPY
    if copy.is_file():
        return copy.read_text(), f"{study.path}, as run (copy kept in {STUDY_COPY})"
    path = Path(study.path)
    if path.is_file():
        return path.read_text(), (f"{study.path}, read when this page was written: it may "
                                  "have changed since the runs")
    return None, f"{study.path} (not found; the validated study below is what ran)"


def _overridden(text: str, study: Study) -> list[str]:
    """The [study] values of the file that the command line replaced (``--runs``, ``--seed``)."""
    try:
        table = tomllib.loads(text).get("study", {})
    except tomllib.TOMLDecodeError:
        return []
    notes = []
    for key, value in (("runs", study.runs), ("seed", study.seed)):
        if key in table and table[key] != value:
            notes.append(f"{key} = {table[key]} in the file, {value} as run (--{key})")
    return notes


def _study_file(out: Path, study: Study) -> str:
    text, where = _study_text(out, study)
    parts = ['<section id="study-file"><h2>Study file</h2>', f'<p class="note">{_e(where)}</p>']
    if text is not None:
        over = _overridden(text, study)
        if over:
            parts.append(f'<p class="note">Overridden on the command line: {_e("; ".join(over))}'
                         "</p>")
        parts.append(f"<pre>{_e(text)}</pre>")
    parts.append("<details><summary>The validated study (study.json)</summary>"
                 f"<pre>{_e(json.dumps(study.to_json(), indent=1))}</pre></details></section>")
    return "\n".join(parts)


def _value_counts(values: Sequence[Any]) -> str:
    counts = Counter("not recorded" if v is None else str(v) for v in values)
    if len(counts) == 1:
        return next(iter(counts))
    return "; ".join(f"{v} ({n} runs)" for v, n in counts.most_common())


def machine_rows(records: Sequence[dict[str, Any]]) -> list[tuple[str, str]]:
    """(title, value) of every provenance key over the records (values with their counts of
    runs where runs differ), and the evaluation path the controllers used."""
    provs = [r.get("provenance", {}) for r in records]
    rows = [(title, _value_counts([p.get(key) for p in provs])) for key, title in PROVENANCE]
    used = [r.get("meta", {}).get("controller_config", {}).get("eval_path_used")
            for r in records]
    used = [u for u in used if u is not None]
    if used:
        rows.append(("evaluation path used (controllers that report it)", _value_counts(used)))
    return rows


def _machine(records: Sequence[dict[str, Any]]) -> str:
    rows = "".join(f'<tr><th scope="row">{_e(k)}</th><td>{_e(v)}</td></tr>'
                   for k, v in machine_rows(records))
    return ('<section id="machine"><h2>Code and machine</h2><p class="note">From the '
            f"provenance of the {len(records)} run records.</p>"
            f'<table class="machine"><tbody>{rows}</tbody></table></section>')


# ----------------------------------------------------------------------------- page
def page(out: str | Path, study: Study, records: Sequence[dict[str, Any]],
         summary: Summary) -> str:
    """The HTML text of the study page of the results folder ``out``."""
    out = Path(out)
    figs = figure_files(out, study)
    by_comp: dict[str | None, list[Path]] = {}
    for label, path in figs:
        by_comp.setdefault(label, []).append(path)
    s = summary
    nav = [f'<li><a href="#comparison-{i}">{_e(c.label)}</a></li>'
           for i, c in enumerate(s.comparisons)]
    nav += ['<li><a href="#study-figures">Study figures</a></li>'] if by_comp.get(None) else []
    nav += ['<li><a href="#study-file">Study file</a></li>',
            '<li><a href="#machine">Code and machine</a></li>']
    body = [f"<h1>Study {_e(s.study)}</h1>"]
    if s.description:
        body.append(f'<p class="description">{_e(s.description)}</p>')
    body += [_study_facts(s, records), f"<nav><ol>{''.join(nav)}</ol></nav>"]
    body += [_comparison(s, c, i, by_comp.get(c.label, []), out)
             for i, c in enumerate(s.comparisons)]
    if by_comp.get(None):
        body.append('<section id="study-figures"><h2>Study figures</h2>'
                    f"{_figures(out, by_comp[None])}</section>")
    body += [_study_file(out, study), _machine(records),
             f'<p class="note">Written by nmpcbench {_e(nmpcbench.__version__)} '
             "(<code>nmpcbench html DIR</code> writes it again).</p>"]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>nmpcbench: {_e(s.study)}</title><style>{CSS}</style></head>\n<body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def write_page(out: str | Path, study: Study, records: Sequence[dict[str, Any]],
               summary: Summary) -> Path:
    """Write ``out/index.html`` (see the module docstring); return its path."""
    path = Path(out) / PAGE
    path.write_text(page(out, study, records, summary), encoding="utf-8")
    return path
