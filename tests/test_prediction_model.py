"""The prediction model chosen in the study file (``[[controller]] model = {...}``) and on the
command line (``simulate --model rk4:2``): the controller predicts with it, the true plant keeps
the scenario's, the run records it, and a study without it keeps its run digests."""

import json
import textwrap
from dataclasses import replace

import pytest

import nmpcbench as nb
from nmpcbench.cli import main
from nmpcbench.study.runner import expand

STUDY = """
[study]
name = "pm"
runs = 1
[[variant]]
label = "CSTR"
plant = "cstr"
duration = 0.5
[[controller]]
label = "NMPC euler"
name = "nmpc"
estimator = "true"
[[controller]]
label = "NMPC rk4"
name = "nmpc"
estimator = "true"
model = { method = "rk4", substeps = 2 }
"""


def test_the_study_file_chooses_the_prediction_model(tmp_path):
    (tmp_path / "s.toml").write_text(textwrap.dedent(STUDY))
    study = nb.load_study(tmp_path / "s.toml")
    specs = {s.controller: s for s in expand(study)}
    assert not specs["NMPC euler"].model  # the default model: nothing chosen
    assert specs["NMPC rk4"].model_choice() == {"method": "rk4", "substeps": 2}
    assert specs["NMPC euler"].hash != specs["NMPC rk4"].hash
    res = nb.run_study(study, tmp_path / "out", workers=1, plots=False)
    rec = {r["controller"]: r for r in res.records}
    flat = json.dumps(rec["NMPC rk4"])
    assert '"method": "rk4"' in flat and '"substeps": 2' in flat
    assert '"method": "rk4"' not in json.dumps(rec["NMPC euler"])
    # the same plant and noise, another prediction model: other inputs
    u = [res.trajectories("CSTR", k, 0).filter(like="qc").to_numpy() for k in specs]
    assert abs(u[0] - u[1])[:-1].max() > 1.0  # the last sample holds no input (NaN)


@pytest.mark.parametrize("bad, match", [
    ("{ method = 'trapezoid' }", "model.method"),
    ("{ method = 'collocation', scheme = 'gauss' }", "model.scheme"),
    ("{ method = 'collocation', degree = 0 }", "model.degree"),
    ("{ method = 'rk4', degree = 2 }", "model.degree"),
    ("{ substeps = 0 }", "model.substeps"),
    ("{ steps = 2 }", "unknown key 'steps'"),
])
def test_a_bad_model_is_refused_at_load(tmp_path, capsys, bad, match):
    text = textwrap.dedent(STUDY).replace('model = { method = "rk4", substeps = 2 }',
                                          f"model = {bad}")
    (tmp_path / "s.toml").write_text(text)
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_simulate_takes_the_model_on_the_command_line(capsys):
    assert main(["simulate", "--plant", "cstr", "--controller", "nmpc", "--estimator", "true",
                 "--duration", "0.3", "--model", "rk4:2"]) == 0
    assert "status: ok" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["simulate", "--plant", "cstr", "--controller", "nmpc", "--model", "rk5"])


def test_a_collocation_model_runs_and_is_recorded(tmp_path, capsys):
    """``model = { method = "collocation", ... }``: the defaults are spelled out in the spec,
    the run records degree and scheme, the loop runs; the same on the command line."""
    text = textwrap.dedent(STUDY).replace('model = { method = "rk4", substeps = 2 }',
                                          'model = { method = "collocation", degree = 3 }')
    (tmp_path / "s.toml").write_text(text)
    # read, not dry-run (the run builds the cell), and only the collocation cell run: the
    # Euler one is test_the_study_file_chooses_the_prediction_model's
    study = nb.load_study(tmp_path / "s.toml", build=False)
    spec = {s.controller: s for s in expand(study)}["NMPC rk4"]
    assert spec.model_choice() == {"method": "collocation", "substeps": 1, "degree": 3,
                                   "scheme": "radau"}
    study = replace(study, variants=tuple(replace(v, controllers=("NMPC rk4",))
                                          for v in study.variants))
    res = nb.run_study(study, tmp_path / "out", workers=1, plots=False)
    rec = {r["controller"]: r for r in res.records}["NMPC rk4"]
    assert rec["status"] == "ok"
    assert rec["meta"]["model"] == {"method": "collocation", "substeps": 1, "degree": 3,
                                    "scheme": "radau"}
    assert main(["simulate", "--plant", "cstr", "--controller", "nmpc", "--estimator", "ekf",
                 "--duration", "0.3", "--model", "collocation:1:legendre:2"]) == 0
    assert "status: ok" in capsys.readouterr().out


def test_one_model_one_digest(tmp_path):
    """{method = "rk4"} and {method = "rk4", substeps = 1} are the same model: one digest."""
    a = textwrap.dedent(STUDY).replace('model = { method = "rk4", substeps = 2 }',
                                       'model = { method = "rk4" }')
    b = textwrap.dedent(STUDY).replace('model = { method = "rk4", substeps = 2 }',
                                       'model = { method = "rk4", substeps = 1 }')
    (tmp_path / "a.toml").write_text(a)
    (tmp_path / "b.toml").write_text(b)
    ha = {s.controller: s.hash for s in expand(nb.load_study(tmp_path / "a.toml"))}
    hb = {s.controller: s.hash for s in expand(nb.load_study(tmp_path / "b.toml"))}
    assert ha == hb


def test_collocation_degree_and_scheme_reach_the_digest(tmp_path):
    """Degree and scheme change the numbers, so they change the run's digest (resume, the
    tuned cells); the defaults spelled out or left out are one model, one digest."""
    def hashes(model):
        text = textwrap.dedent(STUDY).replace('model = { method = "rk4", substeps = 2 }',
                                              f"model = {model}")
        path = tmp_path / f"s{abs(hash(model))}.toml"
        path.write_text(text)
        return {s.controller: s.hash for s in expand(nb.load_study(path, build=False))}

    default = hashes('{ method = "collocation" }')
    assert default == hashes('{ method = "collocation", degree = 2, scheme = "radau" }')
    for other in ('{ method = "collocation", degree = 3 }',
                  '{ method = "collocation", scheme = "legendre" }'):
        assert hashes(other)["NMPC rk4"] != default["NMPC rk4"]
