"""Loading apart from building: ``read_study`` validates a study file without building a
controller against a plant; the dry run (``nmpcbench.study.load``) builds every cell once
before anything runs, and refuses a cell that cannot be built with one line."""

import textwrap
from pathlib import Path

import pytest
from test_layers import _imports

import nmpcbench as nb
from nmpcbench.core.errors import ConfigError
from nmpcbench.study.config import read_study
from nmpcbench.study.load import dry_run, load_study

CONFIG = Path(__file__).resolve().parents[1] / "nmpcbench" / "study" / "config.py"

#: a horizon only a build against the plant refuses (its problem is too large)
UNBUILDABLE = textwrap.dedent("""
    [study]
    runs = 2
    [[variant]]
    label = "CSTR"
    plant = "cstr"
    [[controller]]
    label = "N"
    name = "nmpc"
    params = { horizon = 100000 }
    """)
MESSAGE = r"s.toml: variant 'CSTR', controller 'N': nmpc: horizon = 100000 would build"


def test_config_imports_neither_codegen_nor_the_closed_loop():
    imported = _imports(CONFIG)
    for banned in ("nmpcbench.compute.codegen", "nmpcbench.core.simulate",
                   "nmpcbench.study.load"):
        assert not any(m == banned or m.startswith(banned + ".") for m in imported), banned
    assert "nmpcbench.compute" not in imported  # `from nmpcbench.compute import codegen`


def test_reading_validates_and_the_dry_run_builds(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(UNBUILDABLE)
    study = read_study(path)  # parameters valid, plant built: no controller built yet
    assert study.controllers[0].params == {"horizon": 100000}
    with pytest.raises(ConfigError, match=MESSAGE):
        dry_run(study)
    with pytest.raises(ConfigError, match=MESSAGE):
        load_study(path)
    assert load_study(path, build=False) == study
    assert nb.load_study is load_study


def test_a_study_built_in_python_is_dry_run_unless_asked_not_to(tmp_path):
    tables = ({"name": "py", "runs": 2}, [{"label": "CSTR", "plant": "cstr"}],
              [{"label": "N", "name": "nmpc", "params": {"horizon": 100000}}])
    with pytest.raises(ConfigError, match="variant 'CSTR', controller 'N': nmpc: horizon"):
        nb.Study.build(*tables, base=tmp_path)
    assert nb.Study.build(*tables, base=tmp_path, build=False).name == "py"


def test_the_dry_run_leaves_the_jacobian_choice_to_the_runs_and_still_refuses_bad_options(
        tmp_path, monkeypatch):
    """What no configuration can make fail and only the runs need (NMPC's choice between the
    forward- and reverse-mode Jacobian, made by building both) is left out of the dry run;
    the controller is built all the same (a solver option CasADi does not know is refused),
    and a build outside the dry run makes the choice."""
    from nmpcbench.controllers.nmpc import solvers
    from nmpcbench.core.simulate import ClosedLoop
    from nmpcbench.plugins.registry import create_controller, create_plant

    chosen = []
    real = solvers.jacobian_mode
    monkeypatch.setattr(solvers, "jacobian_mode",
                        lambda nlp, mode="auto": chosen.append(mode) or real(nlp, mode))
    text = UNBUILDABLE.replace("horizon = 100000", 'horizon = 5, solver = "sqp"')
    path = tmp_path / "s.toml"
    path.write_text(text)
    load_study(path)
    assert chosen == []
    path.write_text(text.replace('solver = "sqp"',
                                 'solver = "sqp", solver_options = { no_such_option = 1 }'))
    with pytest.raises(ConfigError, match="controller 'N'.*no_such_option"):
        load_study(path)
    ClosedLoop(create_plant("cstr"), create_controller("nmpc", {"horizon": 5, "solver": "sqp"}))
    assert chosen and set(chosen) == {"auto"}
