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
