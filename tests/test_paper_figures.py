"""The paper's figures (`nmpcbench plot --paper`) from tiny runs of the shipped studies: every
file written, each figure drawing the data its caption names, missing studies named with the
command that makes them."""

import re
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from nmpcbench.cli import main
from nmpcbench.report import paper_figures as pf
from nmpcbench.study.load import load_study
from nmpcbench.study.results import load_results
from nmpcbench.study.runner import run_study

STUDIES = Path(__file__).resolve().parents[1] / "studies"
#: the shipped studies cut to what the figures read: their comparisons (shorter), the CACC
#: rows of Table 5, a few runs; labels and names unchanged
RUNS = {"paper_table5": 2, "cstr_nongaussian": 2, "cstr_sensitivity": 2, "cstr_montecarlo": 3}
DURATION = {"cstr": 1.0, "cart_spring": 6.0, "quadrotor": 2.0}
TABLE5_CONTROLLERS = ("CACC", "CACC (robust)")


def tiny(name: str):
    # read, not dry-run: the runs build the cells kept, and every shipped study's dry run is
    # test_config.test_shipped_studies_load's (here it built all of Table 5's 100 cells)
    study = load_study(STUDIES / f"{name}.toml", runs=RUNS[name], build=False)
    used = {f.variant for f in pf.FIGURES if f.study == name}
    keep = TABLE5_CONTROLLERS if name == "paper_table5" else None
    variants = tuple(
        replace(v, overrides={**v.overrides, "duration": DURATION[v.plant]},
                controllers=tuple(c for c in v.controllers if keep is None or c in keep))
        for v in study.variants if v.label in used)
    labels = {c for v in variants for c in v.controllers}
    return replace(study, variants=variants,
                   controllers=tuple(c for c in study.controllers if c.label in labels))


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("paper") / "results"
    for name in RUNS:
        run_study(tiny(name), root / name, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def results(root):
    return {name: load_results(root / name) for name in RUNS}


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def test_every_figure_is_written(root, tmp_path):
    res = pf.write_paper_figures(root, tmp_path / "figs")
    assert res.missing == () and res.notes == ()
    names = sorted(p.name for p, _ in res.written)
    expected = sorted([f"fig{n:02d}_{c}.png" for n in (3, 4, 5, 8, 9, 11, 12)
                       for c in ("cacc", "cacc-robust")] + ["fig06.png"])
    assert names == expected
    for path, what in res.written:
        w, h = png_size(path)
        assert w >= 900 and h >= 500, (path.name, w, h)
        assert path.stat().st_size > 40_000  # drawn panels, not an empty canvas
        assert what.startswith(f"Figure {int(path.name[3:5])}: ")


def lines(ax) -> dict[str, np.ndarray]:
    return {ln.get_label(): np.asarray(ln.get_ydata(), float) for ln in ax.get_lines()}


def same(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = min(a.size, b.size)  # estimates and measurements end at t_K-1
    return a.size >= b.size - 1 and np.allclose(a[:n], b[:n], equal_nan=True)


def text_of(fig) -> str:
    return " ".join(t.get_text() for t in fig.texts)


@pytest.mark.parametrize("number, variant", [(3, "CSTR 6.5 min, Gaussian noise"),
                                             (4, "CSTR 6.5 min, uniform noise")])
def test_cstr_figures_show_that_variants_cacc_run(results, number, variant):
    res = results["cstr_nongaussian"]
    fig, src = pf.build(pf.figure(number), res, "CACC")
    assert (src.results.study.name, src.variant, src.controller, src.seed) == (
        "cstr_nongaussian", variant, "CACC", res.study.seed)
    df = res.trajectories(variant, "CACC", res.study.seed)
    a, b, c = fig.axes
    la, lc = lines(a), lines(c)
    assert same(la["true"], df["C [mol/l]"]) and same(la["estimated"], df["C_hat [mol/l]"])
    assert same(la["set point"], df["C_ref [mol/l]"])
    assert same(lc["true"], df["T [K]"]) and same(lc["measured"], df["T_meas [K]"])
    assert same(lc["estimated"], df["T_hat [K]"])
    stairs = [p for p in b.patches if p.get_label() == "input"]
    assert len(stairs) == 1 and np.allclose(stairs[0].get_data().values,
                                            df["qc [l/min]"].to_numpy()[:-1])
    bounds = sorted({float(ln.get_ydata()[0]) for ln in b.get_lines()})
    assert bounds == [80.0, 120.0]  # the coolant flow's bounds, l/min
    other = res.trajectories(pf.figure(7 - number).variant, "CACC", res.study.seed)
    assert not same(la["true"], other["C [mol/l]"])  # the other noise is another run
    words = text_of(fig)
    assert f"Figure {number}. Performance of the proposed algorithm" in words
    noise = "with Gaussian noise" if number == 3 else "with non-Gaussian noise"
    assert noise in words.replace("\n", " ")
    rec = next(r for r in res.records if (r["variant"], r["controller"], r["seed"]) ==
               (variant, "CACC", res.study.seed))
    assert f"seed {res.study.seed} ({rec['outcome']})" in words.replace("\n", " ")
    assert "study cstr_nongaussian" in words and "commit " in words
    assert rec["provenance"]["source_hash"] in words.replace("\n", "")


def test_cart_and_quadrotor_figures_read_their_comparisons(results):
    res = results["paper_table5"]
    seed = res.study.seed
    fig, src = pf.build(pf.figure(9), res, "CACC (robust)")
    df = res.trajectories("cart and spring 6 s", "CACC (robust)", seed)
    a, b = fig.axes
    assert same(lines(a)["estimated"], df["x1_hat [m]"])
    assert same(lines(b)["measured"], df["x2_meas [m/s]"])
    fig, _ = pf.build(pf.figure(8), res, "CACC")
    df = res.trajectories("cart and spring 6 s", "CACC", seed)
    assert same(lines(fig.axes[0])["x2 true"], df["x2 [m/s]"])
    # quadrotor: angles drawn in degrees; case 1 has no estimate, case 2 its measured angles
    fig, _ = pf.build(pf.figure(11), res, "CACC")
    df = res.trajectories("quadrotor case 1 (10 s)", "CACC", seed)
    la = lines(fig.axes[0])
    assert same(la["theta true"], np.degrees(df["theta [rad]"]))
    assert same(la["psi set point"], np.degrees(df["psi_ref [rad]"]))
    assert not any("estimated" in k for ax in fig.axes for k in lines(ax))
    fig, src = pf.build(pf.figure(12), res, "CACC")
    assert src.plant.case == "case2"
    df = res.trajectories("quadrotor case 2 (10 s)", "CACC", seed)
    roll_rate, roll = fig.axes[0], fig.axes[1]
    assert roll_rate.get_title(loc="left") == "(a) estimated and true roll rate"
    assert roll.get_title(loc="left") == "(b) estimated, true and measured roll angle"
    assert same(lines(roll)["measured"], np.degrees(df["phi_meas [rad]"]))
    assert same(lines(roll_rate)["estimated"], np.degrees(df["dphi_hat [rad/s]"]))
    assert fig.axes[-1].get_title(loc="left") == "(g) control signals"
    assert roll.get_ylabel() == "phi [deg]" and fig.axes[-1].get_ylabel() == "u1, u2, u3 [N m]"


def test_sensitivity_figure_rows_and_statistics(results):
    res = results["cstr_sensitivity"]
    fig, _ = pf.build(pf.figure(5), res, "CACC (robust)")
    swept = [c for c in res.study.controllers if c.base_label == "CACC (robust)"]
    n_keys = len({c.sweep_key for c in swept})
    assert len(fig.axes) == 2 * n_keys == 12  # w_TE, w_CE, w_CS, T_p, sigma_v, N_t
    assert "controller 'CACC (robust)' (cacc, \"variant\": \"robust\"), one-at-a-time" in \
        text_of(fig).replace("\n", " ")
    comp = res.summary.comparison("CSTR 6.5 min")
    first = [c for c in swept if c.sweep_key == "w_TE"]
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    for c, text in zip(first, legend, strict=False):
        st = comp.cell(c.label).criteria["ISE"]
        assert text.startswith(f"$w_{{TE}}$ = {c.sweep_value}: ISE {st.mean:.3g} ± ")
        df = res.trajectories("CSTR 6.5 min", c.label, res.study.seed)
        assert same(lines(fig.axes[0])[text], df["C [mol/l]"])
    assert fig.axes[0].get_title(loc="left").startswith("(a) effect of $w_{TE}$")
    assert fig.axes[-1].get_title(loc="left").startswith("(l) effect of $N_t$")


def test_rmse_figure_ends_at_the_summary_mean(results):
    res = results["cstr_montecarlo"]
    fig, src = pf.build(pf.figure(6), res)
    assert src.controller is None
    comp = res.summary.comparison("CSTR 6.5 min")
    drawn = lines(fig.axes[0])
    assert set(drawn) <= set(res.study.variants[0].controllers) and len(drawn) >= 3
    for lab, y in drawn.items():
        assert y.size == RUNS["cstr_montecarlo"]
        assert y[-1] == pytest.approx(comp.cell(lab).rmse["C"].mean, rel=1e-12)
    assert fig.axes[0].get_xlabel() == "number of runs"
    assert fig.axes[0].get_ylabel() == "RMSE of C [mol/l]"


def test_missing_studies_name_the_command(root, tmp_path, capsys):
    partial = tmp_path / "some"
    partial.mkdir()
    (partial / "t5").symlink_to(root / "paper_table5")  # found by its study.json's name
    out = tmp_path / "figs"
    assert main(["plot", "--paper", str(partial), "--out", str(out), "--controller",
                 "CACC"]) == 2
    cap = capsys.readouterr()
    missing = [ln for ln in cap.err.splitlines() if ln.startswith("missing: ")]
    assert len(missing) == 3 and len(cap.err.splitlines()) == 3
    for study, figs in (("cstr_nongaussian", "Figs. 3, 4 need"),
                        ("cstr_sensitivity", "Fig. 5 needs"), ("cstr_montecarlo", "Fig. 6 needs")):
        line = next(ln for ln in missing if f"study {study!r}" in ln)
        assert line.startswith(f"missing: {figs} the results of study {study!r}: not found")
        assert f"`nmpcbench run studies/{study}.toml --out {partial / study}`" in line
    assert sorted(p.name for p in out.glob("*.png")) == [
        "fig08_cacc.png", "fig09_cacc.png", "fig11_cacc.png", "fig12_cacc.png"]
    assert all(str(out) in ln for ln in cap.out.splitlines())


def test_options_and_their_errors(root, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", "--paper", str(root), "--out", str(out), "--figure", "3",
                 "--controller", "NMPC+PF", "--seed", "1", "--format", "pdf"]) == 0
    assert [p.name for p in out.iterdir()] == ["fig03_nmpc-pf.pdf"]
    assert "'NMPC+PF', seed 1" in capsys.readouterr().out
    assert main(["plot", "--paper", str(root), "--out", str(out), "--figure", "5",
                 "--controller", "NMPC+PF"]) == 0  # not swept there: a note, no figure
    assert "has no sweep of 'NMPC+PF'" in capsys.readouterr().err
    res = pf.write_paper_figures(root, out, numbers=[3, 6], controllers=["CACC"], seed=7)
    assert [p.name for p, _ in res.written] == ["fig06.png"]  # Fig. 6 shows every run
    assert len(res.failed) == 1 and re.search(
        r"Figure 3: no run of 'CACC' with seed 7 .*\(recorded seeds: \[0, 1\]\); give --seed",
        res.failed[0])
    empty = tmp_path / "empty" / "cstr_nongaussian"
    empty.mkdir(parents=True)
    (empty / "study.json").write_text((root / "cstr_nongaussian" / "study.json").read_text())
    assert main(["plot", "--paper", str(empty.parent), "--out", str(out), "--figure",
                 "3"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"missing: Fig. 3 needs the results of study 'cstr_nongaussian': {empty} holds no run "
        f"records; run `nmpcbench run studies/cstr_nongaussian.toml --out {empty}`")
    assert main(["plot", "--paper", str(root), "--figure", "10"]) == 2
    assert "1, 2, 7 and 10 are a flowchart and schematics" in capsys.readouterr().err
    assert main(["plot", str(root / "paper_table5"), "--paper", str(root)]) == 2
    assert main(["plot"]) == 2
    assert "give a results folder DIR, or --paper" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.interpreted
def test_shipped_studies_end_to_end(tmp_path, capsys):
    """The shipped studies as they are, two runs each, then every figure."""
    root = tmp_path / "results"
    for name in RUNS:
        assert main(["run", str(STUDIES / f"{name}.toml"), "--runs", "2", "--out",
                     str(root / name), "--quiet", "--no-plots", "--workers", "2"]) == 0
        assert (root / name / "index.html").stat().st_size > 10_000
    capsys.readouterr()
    assert main(["plot", "--paper", str(root), "--out", str(tmp_path / "figs")]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 15
