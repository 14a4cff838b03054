"""The shipped robustness and benchmark studies run end to end in a short form (2 runs, short
durations): every cell is recorded, mismatch draws are paired, the constraint columns are in
the tables."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

import nmpcbench as nb
from nmpcbench.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _short(path: Path, tmp_path: Path, fraction: float, floor: float) -> Path:
    """The study with every variant's duration cut to ``fraction`` of its plant's (at least
    ``floor`` time units and past every disturbance's start), written as TOML."""
    raw = tomllib.loads(path.read_text())
    lines = []
    for key, value in raw["study"].items():
        lines.append(f"{key} = {_toml(value)}")
    body = ["[study]", *lines]
    for v in raw["variant"]:
        plant = nb.create_plant(v["plant"], v.get("case"))
        start = max([d.get("time", 0.0) for d in v.get("disturbances", [])], default=0.0)
        v = {**v, "duration": round(max(plant.duration * fraction, floor, start + 1.0), 6)}
        body += ["", "[[variant]]", *(f"{k} = {_toml(x)}" for k, x in v.items())]
    for c in raw["controller"]:
        body += ["", "[[controller]]", *(f"{k} = {_toml(x)}" for k, x in c.items())]
    out = tmp_path / path.name
    out.write_text("\n".join(body) + "\n")
    return out


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, dict):
        return "{ " + ", ".join(f'"{k}" = {_toml(v)}' for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


@pytest.mark.slow
@pytest.mark.interpreted
def test_robustness_study_short(tmp_path):
    path = _short(ROOT / "studies" / "robustness.toml", tmp_path, 0.5, 3.0)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--runs", "2", "--workers", "2",
                 "--quiet", "--no-plots"]) == 0
    res = nb.load_results(out)
    study = res.study
    assert len(res.records) == 2 * sum(len(v.controllers) for v in study.variants)
    df = res.runs
    mis = df[df.variant == "CSTR mismatch"]
    k0 = mis.pivot(index="seed", columns="controller", values="mismatch_k0")
    assert (k0.nunique(axis=1) == 1).all() and k0.iloc[:, 0].nunique() == 2
    assert df[df.variant == "CSTR nominal"]["mismatch_k0"].isna().all()
    md = (out / "table.md").read_text()
    assert "T ≤ 460 K (soft) max [K]" in md and r"\|x1\| ≤ 3 m (soft) max [m]" in md
    assert "viol. steps" in md
    traj = res.trajectories("CSTR disturbed", "PID", 0)
    assert traj["d_T [K/min]"].max() == 60.0


@pytest.mark.slow
@pytest.mark.interpreted
def test_benchmarks_study_short(tmp_path):
    path = _short(ROOT / "studies" / "benchmarks.toml", tmp_path, 0.2, 0.0)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--runs", "2", "--workers", "2",
                 "--quiet", "--no-plots"]) == 0
    res = nb.load_results(out)
    assert len(res.records) == 2 * sum(len(v.controllers) for v in res.study.variants)
    assert {r["status"] for r in res.records} <= {"ok", "diverged"}  # no controller crashed
    plants = {v.plant for v in res.study.variants}
    assert plants == {"cart_pole", "van_de_vusse", "quadruple_tank", "bioreactor"}
    cells = res.cells
    assert np.all(cells["recorded"] == 2)
    md = (out / "table.md").read_text()
    assert md.count("hard failures") == len(res.study.variants)  # every plant has constraints
