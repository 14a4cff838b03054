"""`nmpcbench run | table | plot | check` on a small study."""

import csv
import io
import textwrap

from nmpcbench.cli import main

STUDY = """
[study]
name = "tiny"
runs = 3
reference = "PID"
imports = ["study_helpers"]

[[variant]]
label = "CSTR 1.5 min"
plant = "cstr"
duration = 1.5

[[controller]]
label = "PID"
name = "pid"

[[controller]]
label = "dither"
name = "dither"
params = { amplitude = 1.0, kp = 50.0 }
sweep = { amplitude = [0.5, 2.0] }
"""


def test_run_table_plot(tmp_path, capsys):
    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(STUDY))
    out = tmp_path / "res"
    assert main(["run", str(path), "--out", str(out), "--workers", "1", "--runs", "2",
                 "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "CSTR 1.5 min (error in" in cap.out and "dither amplitude=2.0" in cap.out
    assert max(len(line) for line in cap.out.splitlines()) <= 120  # the terminal summary
    assert "6 runs in" in cap.err and "figure files" in cap.err
    for name in ("summary.json", "table.md", "table.tex", "table.csv", "study.json"):
        assert (out / name).stat().st_size > 0
    figs = {p.name for p in (out / "figures").rglob("*.png")}
    assert {"compute_time.png", "rmse_runs_cstr-1.5-min.png"} <= figs
    assert any(n.startswith("sensitivity_cstr-1.5-min_dither_amplitude") for n in figs)
    assert any(n.startswith("pid_seed0") for n in figs)
    # resume: nothing left to run
    assert main(["run", str(path), "--out", str(out), "--runs", "2", "--quiet",
                 "--no-plots"]) == 0
    assert "0 runs in" in capsys.readouterr().err
    assert main(["table", str(out), "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [r["controller"] for r in rows if r["kind"] == "ours"] == [
        "PID", "dither amplitude=0.5", "dither amplitude=2.0"]
    assert main(["table", str(out), "--format", "tex"]) == 0
    assert r"\begin{tabular}" in capsys.readouterr().out
    assert main(["plot", str(out), "--kind", "compute_time"]) == 0
    assert capsys.readouterr().out.strip().endswith("compute_time.pdf")


def test_cli_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nrnus = 3\n[[variant]]\nplant = "cstr"\n[[controller]]\nname = "pid"\n')
    assert main(["run", str(bad)]) == 2
    assert "bad.toml: study.rnus: unknown key" in capsys.readouterr().err
    assert main(["table", str(tmp_path)]) == 2
    assert "no study.json" in capsys.readouterr().err


def test_trajectory_figures_render_in_parallel_as_serially(tmp_path, monkeypatch, capsys):
    """The trajectory figures render on every core; the same files, in the same order, as
    one process writes them."""
    import nmpcbench.report.study_figures as sf
    from nmpcbench.study.summary import summarize_dir

    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(STUDY))
    out = tmp_path / "res"
    assert main(["run", str(path), "--out", str(out), "--workers", "1", "--runs", "1",
                 "--quiet", "--no-plots"]) == 0
    study, records, summary = summarize_dir(out)
    monkeypatch.setattr(sf.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(sf.os, "sched_getaffinity", lambda _pid: {0, 1}, raising=False)
    parallel = sf.trajectories(out, study, records, summary)
    names = [p.read_bytes()[:8] for p in parallel if p.suffix == ".png"]
    monkeypatch.setattr(sf.os, "cpu_count", lambda: 1)
    monkeypatch.setattr(sf.os, "sched_getaffinity", lambda _pid: {0}, raising=False)
    serial = sf.trajectories(out, study, records, summary)
    cells = {(r["variant"], r["controller"]) for r in records}
    assert parallel == serial and len(parallel) == 2 * len(cells)  # PNG and PDF each
    assert all(n == b"\x89PNG\r\n\x1a\n" for n in names)


def test_plot_draws_the_reference_trajectories_unless_asked_for_all(tmp_path, capsys):
    """By default the trajectories of the study's reference controllers (a comparison without
    one: its first controller); --all-trajectories adds every other controller's."""
    path = tmp_path / "tiny.toml"
    path.write_text(textwrap.dedent(STUDY) + textwrap.dedent("""
        [[variant]]
        label = "CSTR 1 min"
        plant = "cstr"
        duration = 1.0
        controllers = ["dither"]
        """))
    out = tmp_path / "res"
    assert main(["run", str(path), "--out", str(out), "--workers", "1", "--runs", "1",
                 "--quiet", "--no-plots"]) == 0
    capsys.readouterr()

    def drawn(*flags):
        assert main(["plot", str(out), "--kind", "trajectories", *flags]) == 0
        files = capsys.readouterr().out.split()
        return sorted(p.split("/figures/trajectories/")[1] for p in files if p.endswith(".png"))

    assert drawn() == ["cstr-1-min/dither-amplitude=0.5_seed0.png",
                       "cstr-1.5-min/pid_seed0.png"]
    assert drawn("--all-trajectories") == [
        "cstr-1-min/dither-amplitude=0.5_seed0.png", "cstr-1-min/dither-amplitude=2.0_seed0.png",
        "cstr-1.5-min/dither-amplitude=0.5_seed0.png",
        "cstr-1.5-min/dither-amplitude=2.0_seed0.png", "cstr-1.5-min/pid_seed0.png"]
    assert main(["plot", "--paper", str(tmp_path), "--all-trajectories"]) == 2
