"""The printed summary fits 120 columns however long the labels, and keeps the numbers the
full tables hold (the files keep every column)."""

import dataclasses
import textwrap

import nmpcbench as nb
from nmpcbench.report.tables import render
from nmpcbench.report.terminal import WIDTH, terminal

STUDY = """
[study]
name = "term"
runs = 2
paper_values = "paper.csv"
[[variant]]
label = "CSTR 1.5 min"
plant = "cstr"
duration = 1.5
[variant.paper]
problem = "cstr"
horizon = 6.5
rows = { "PID with a long label" = "PID" }
[[controller]]
label = "PID with a long label"
name = "pid"
[[controller]]
label = "hold"
name = "hold"
"""


def test_fits_120_columns_and_keeps_the_means(tmp_path):
    (tmp_path / "s.toml").write_text(textwrap.dedent(STUDY))
    (tmp_path / "paper.csv").write_text("problem,horizon,controller,ISE,IAE,ITSE,ITAE\n"
                                        "cstr,6.5,PID,0.0435,0.8012,0.0941,1.4023\n")
    summary = nb.run_study(tmp_path / "s.toml", tmp_path / "out", workers=1,
                           plots=False).summary
    long = dataclasses.replace(summary, comparisons=tuple(
        dataclasses.replace(c, cells=tuple(
            dataclasses.replace(cell, controller=cell.controller + " and more" * 20)
            for cell in c.cells)) for c in summary.comparisons))
    for s in (summary, long):
        text = terminal(s)
        assert max(len(line) for line in text.splitlines()) <= WIDTH
        cell = s.comparisons[0].cells[0]
        assert f"{cell.stat('ISE').mean:.4g}" in text and "paper: PID" in text
    assert render(summary, "terminal") == terminal(summary)
    assert "± " in render(summary, "md") and "± " not in terminal(summary)
