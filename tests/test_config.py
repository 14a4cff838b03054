"""Study files: validation errors name the file, the key and the fix; every shipped study loads."""

import textwrap
from dataclasses import replace
from pathlib import Path

import pytest
from test_paper_figures import RUNS

from nmpcbench.core.errors import ConfigError
from nmpcbench.study.load import load_study
from nmpcbench.study.runner import expand

STUDIES = sorted((Path(__file__).resolve().parents[1] / "studies").glob("*.toml"))

GOOD = """
[study]
runs = 3
seed = 10
reference = "PID"
paper_values = "table.csv"

[[variant]]
label = "CSTR"
plant = "cstr"
case = "6.5min"
duration = 1.0
[variant.paper]
problem = "cstr"
horizon = 6.5
rows = { PID = "PID" }

[[variant]]
plant = "cart_spring"
controllers = ["PID"]

[[controller]]
label = "PID"
name = "pid"
estimator = "ekf"

[[controller]]
label = "slow PID"
name = "pid"
params = { gain_scale = 0.5 }
sweep = { tau_d = [0.0, 0.1] }
"""

TABLE = "problem,horizon,controller,ISE,IAE,ITSE,ITAE\ncstr,6.5,PID,1,2,3,4\ncstr,6.5,X,5,6,7,8\n"


def write(tmp_path, text, name="s.toml"):
    (tmp_path / "table.csv").write_text(TABLE)
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_good_study_loads_and_expands(tmp_path):
    study = load_study(write(tmp_path, GOOD))
    assert study.name == "s" and study.runs == 3
    assert [v.label for v in study.variants] == ["CSTR", "cart_spring"]
    labels = [c.label for c in study.controllers]
    assert labels == ["PID", "slow PID tau_d=0.0", "slow PID tau_d=0.1"]
    assert study.controller("PID").params == {"estimator": "ekf"}
    assert study.variants[0].overrides == {"duration": 1.0}
    assert study.variants[0].paper.ours == {"PID": "PID"}
    assert set(study.variants[0].paper.rows) == {"PID", "X"}
    specs = expand(study)
    assert len(specs) == 3 * (3 + 1)
    # seed-major and paired: every cell uses seeds 10, 11, 12
    assert [s.seed for s in specs[:4]] == [10] * 4
    assert sorted({s.seed for s in specs if s.controller == "PID"}) == [10, 11, 12]
    assert len({s.key for s in specs}) == len(specs)


def test_runs_and_seed_overrides(tmp_path):
    study = load_study(write(tmp_path, GOOD), runs=7, seed=3)
    assert study.runs == 7 and study.seed == 3


@pytest.mark.parametrize("old,new,match", [
    ("runs = 3", "rnus = 3", r"s.toml: study.rnus: unknown key \(did you mean 'runs'\?\)"),
    ("runs = 3", 'runs = "three"', r"s.toml: study.runs = 'three' must be an integer"),
    ('plant = "cart_spring"', 'plant = "cart"', r"variant\[1\].*unknown plant 'cart'"),
    ('plant = "cart_spring"', "", r"variant\[1\].plant: missing"),
    ('name = "pid"\nestimator', 'name = "pdi"\nestimator',
     r"controller\[0\].name: controller 'pdi' is not registered \(did you mean 'pid'\?\)"),
    ("gain_scale = 0.5", "gain_scal = 0.5", r"'slow PID tau_d=0.0'.*gain_scal: unknown "
     r"parameter.*did you mean 'gain_scale'"),
    ('estimator = "ekf"', 'estimator = "kalman"', r"unknown estimator 'kalman'"),
    ('reference = "PID"', 'reference = "NMPC"', r"study.reference: no controller labelled"),
    ('controllers = ["PID"]', 'controllers = ["PDI"]', r"variant\[1\].controllers: no "
     r"controller labelled 'PDI' \(did you mean 'PID'\?\)"),
    ("horizon = 6.5", "horizon = 7", r"variant\[0\].paper: table.csv has no rows for problem "
     r"'cstr', horizon 7"),
    ('rows = { PID = "PID" }', 'rows = { PID = "Pid" }', r"has no controller 'Pid'"),
    ('case = "6.5min"', 'case = "6min"', r"no case '6min'"),
    ("duration = 1.0", "duration = 0.01", r"duration"),
    ('[[controller]]\nlabel = "slow PID"', '[[controller]]\nlabel = "PID"\nname = "pid"\n'
     '[[controller]]\nlabel = "slow PID"', r"label 'PID' is used twice"),
    ("[study]", "[studdy]\n[study]", r"studdy: unknown top-level key"),
    ("duration = 1.0", "overrides = { x0 = [0.1] }", r"x0 has 1 entries but needs 2"),
    ('paper_values = "table.csv"', 'paper_values = "nope.csv"', r"cannot read .*nope.csv"),
    ("runs = 3", "runs = 3\nfigures = [\"movie\"]", r"study.figures = 'movie' must be one of"),
])
def test_errors_name_file_key_and_fix(tmp_path, old, new, match):
    assert old in GOOD
    with pytest.raises(ConfigError, match=match):
        load_study(write(tmp_path, GOOD.replace(old, new, 1)))


def test_toml_syntax_error(tmp_path):
    with pytest.raises(ConfigError, match=r"s.toml: not valid TOML"):
        load_study(write(tmp_path, GOOD + "\n[[controller]\n"))


def test_per_variant_controller_params_are_validated(tmp_path):
    text = GOOD.replace('controllers = ["PID"]',
                        'controllers = ["PID"]\ncontroller_params = { PID = { kpp = 1 } }')
    with pytest.raises(ConfigError, match=r"controller_params.PID.*kpp: unknown parameter"):
        load_study(write(tmp_path, text))
    ok = load_study(write(tmp_path, GOOD.replace(
        'controllers = ["PID"]', 'controllers = ["PID"]\ncontroller_params = { PID = '
        '{ estimator = "true" } }')))
    specs = [s for s in expand(ok) if s.variant == "cart_spring"]
    assert all(s.params["estimator"] == "true" for s in specs)


@pytest.mark.parametrize("path", STUDIES, ids=[p.name for p in STUDIES])
def test_shipped_studies_load(path):
    study = load_study(path)
    assert study.variants and study.controllers
    assert expand(study)


#: shipped studies run end to end by other slow tests, not a second time here: by
#: test_paper_figures.test_shipped_studies_end_to_end (two runs per cell, their pages and the
#: paper's figures) and test_baseline's quick rerun (every run, then `nmpcbench check`)
END_TO_END = set(RUNS) | {"quick"}
RUN_HERE = [p for p in STUDIES if p.stem not in END_TO_END]


@pytest.mark.slow
@pytest.mark.interpreted
@pytest.mark.parametrize("path", RUN_HERE, ids=[p.name for p in RUN_HERE])
def test_shipped_studies_run(path, tmp_path):
    """Every other shipped study runs end to end (one run per cell) and gives its table."""
    from nmpcbench.report.tables import render
    from nmpcbench.study.runner import load_records, load_study_dir, run_study
    from nmpcbench.study.summary import summarize

    study = load_study(path, runs=1)
    if study.tuning is not None:  # the tuning phase end to end too, on 2 candidates per cell
        study = replace(study, tuning=replace(study.tuning, budget=2,
                                              seeds=study.tuning.seeds[:1]))
    run_study(study, tmp_path, workers=2, progress=False)
    study = load_study_dir(tmp_path)  # as run: a tuned study with its tuned parameters
    records = load_records(tmp_path, study)
    assert len(records) == len(expand(study))
    assert "## " in render(summarize(study, records), "md")


def test_shipped_studies_run_by_name(tmp_path):
    """`nmpcbench run quick` from any folder: a name resolves to the packaged file, whose
    paper values resolve beside it; an unknown name lists the shipped ones."""
    from nmpcbench.core.errors import ConfigError
    from nmpcbench.study.shipped import resolve_study, shipped_studies

    shipped = shipped_studies()
    assert {"quick", "paper_table5"} <= set(shipped)
    assert resolve_study("quick") == shipped["quick"] == resolve_study("quick.toml")
    study = load_study("quick", build=False)
    assert study.name == "quick" and Path(study.variants[0].paper.source).is_file()
    own = tmp_path / "quick.toml"  # a file of that name wins over the shipped one
    own.write_text("")
    assert resolve_study(own) == own
    with pytest.raises(ConfigError, match="shipped study.*quick"):
        resolve_study("no_such_study")


def test_a_study_built_in_python_is_validated_like_a_file(tmp_path):
    import nmpcbench as nb

    study = nb.Study.build({"name": "mine", "runs": 2},
                           [{"label": "CSTR", "plant": "cstr", "duration": 1.0}],
                           [{"label": "PID", "name": "pid"}, {"label": "hold", "name": "hold"}])
    assert study.name == "mine" and study.runs == 2 and len(study.controllers) == 2
    path = tmp_path / "mine.toml"
    path.write_text(textwrap.dedent("""
        [study]
        name = "mine"
        runs = 2
        [[variant]]
        label = "CSTR"
        plant = "cstr"
        duration = 1.0
        [[controller]]
        label = "PID"
        name = "pid"
        [[controller]]
        label = "hold"
        name = "hold"
    """))
    from_file = load_study(path)
    assert study.variants == from_file.variants and study.controllers == from_file.controllers
    with pytest.raises(ConfigError, match="runs"):
        nb.Study.build({"name": "bad", "runs": 1.5}, [{"plant": "cstr", "label": "C"}],
                       [{"name": "pid"}])
    with pytest.raises(ConfigError, match="name"):
        nb.Study.build({"runs": 1}, [{"plant": "cstr", "label": "C"}], [{"name": "pid"}])
    with pytest.raises(ConfigError, match="unknown|no plant|plant"):
        nb.Study.build({"name": "x"}, [{"plant": "no_such_plant", "label": "C"}],
                       [{"name": "pid"}])
    res = nb.run_study(study, tmp_path / "out", workers=1, plots=False)
    assert len(res.runs) == 4 and (tmp_path / "out" / "table.md").is_file()


def test_a_folder_named_like_a_shipped_study_does_not_shadow_it(tmp_path, monkeypatch):
    from nmpcbench.study.shipped import resolve_study, shipped_studies

    (tmp_path / "quick").mkdir()  # e.g. `nmpcbench run quick --out quick`, then again
    monkeypatch.chdir(tmp_path)
    assert resolve_study("quick") == shipped_studies()["quick"]
    (tmp_path / "folder").mkdir()
    with pytest.raises(ConfigError, match="is a folder"):
        resolve_study("folder")
