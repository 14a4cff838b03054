"""The README's 'Adding a plant' and 'Adding a controller' examples work as written."""

import re
from pathlib import Path

import numpy as np

from nmpcbench.core.metrics import evaluate
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins import registry

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks():
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_plugin_examples_run():
    plant_code, ctrl_code = _python_blocks()[:2]
    ns: dict = {}
    exec(plant_code, ns)
    exec(ctrl_code, ns)
    registry.register_plant(ns["ENTRY"])
    registry.register_controller("offset", ns["Offset"])
    try:
        plant = registry.create_plant("tank")
        run = simulate(plant, registry.create_controller("offset", {"offset": 0.5}), seed=0)
        assert run.status == "ok" and np.isfinite(evaluate(run)["ISE"])
        assert np.all(run.u == 0.5)
        pid = simulate(plant, registry.create_controller("pid", {"kp": 2.0, "ki": 1.0,
                                                                 "kd": 0.0}), seed=0)
        assert abs(pid.x[-1, 0] - 1.0) < 0.2  # the PID works on a plugged-in plant
        assert "tank" in registry.names("plant")
    finally:
        registry._extra["plant"].pop("tank", None)
        registry._extra["controller"].pop("offset", None)


def test_readme_python_example_runs(tmp_path, monkeypatch):
    """The 'From Python' block, with the quick study cut down to one short run per cell."""
    import nmpcbench as nb

    block = next(b for b in _python_blocks() if "nb.run_study(" in b)
    real = nb.run_study

    def small(study, out, **kw):
        s = nb.load_study(study, runs=1)
        short = tmp_path / "quick"
        return real(s, short, **{**kw, "workers": 1, "progress": False})

    monkeypatch.setattr(nb, "run_study", small)
    ns: dict = {}
    exec(block, ns)
    assert ns["run"].status == "ok"
    assert len(ns["res"].runs) == sum(len(v.controllers) for v in ns["res"].study.variants)


def test_import_option_makes_a_runtime_plugin_visible_to_list_and_simulate(
        tmp_path, monkeypatch, capsys):
    from nmpcbench import cli

    plant_code = _python_blocks()[0]
    (tmp_path / "tank_cli_mod.py").write_text(
        plant_code + "\nfrom nmpcbench.plugins.registry import register_plant as _r\n_r(ENTRY)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        assert cli.main(["list"]) == 0
        assert "  tank " not in capsys.readouterr().out
        assert cli.main(["list", "--import", "tank_cli_mod"]) == 0
        assert "  tank " in capsys.readouterr().out
        assert cli.main(["simulate", "--import", "tank_cli_mod", "--plant", "tank",
                         "--controller", "pid", "--set", "kp=2", "--set", "ki=1",
                         "--set", "kd=0"]) == 0
        assert "status: ok" in capsys.readouterr().out
        assert cli.main(["list", "--import", "no_such_module_xyz"]) == 2
        assert "--import: cannot import 'no_such_module_xyz'" in capsys.readouterr().err
    finally:
        registry._extra["plant"].pop("tank", None)


def test_public_api_lists_what_it_exports():
    import nmpcbench as nb

    assert "classify" in dir(nb) and "load_results" in dir(nb) and "FailureMode" in dir(nb)
    assert "Any" not in dir(nb) and "TYPE_CHECKING" not in dir(nb)
    assert all(hasattr(nb, name) for name in nb.__all__)


def test_results_of_a_runtime_plugin_read_after_its_registration_is_gone(tmp_path, monkeypatch):
    """load_results imports the study's ``imports``: a fresh session that never imported the
    plugin still reads its trajectories (the plant is rebuilt from the registry)."""
    import sys
    import textwrap

    import nmpcbench as nb

    (tmp_path / "tank_results_mod.py").write_text(
        _python_blocks()[0]
        + "\nfrom nmpcbench.plugins.registry import register_plant as _r\n_r(ENTRY)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    study = tmp_path / "s.toml"
    study.write_text(textwrap.dedent("""
        [study]
        name = "tankres"
        runs = 1
        imports = ["tank_results_mod"]
        [[variant]]
        label = "tank"
        plant = "tank"
        [[controller]]
        label = "hold"
        name = "hold"
    """))
    try:
        nb.run_study(study, tmp_path / "res", workers=1, progress=False, plots=False)
        registry._extra["plant"].pop("tank", None)  # as in a new session
        sys.modules.pop("tank_results_mod", None)
        res = nb.load_results(tmp_path / "res")
        traj = res.trajectories("tank", "hold", 0)
        assert len(traj) > 1 and "tank" in registry.names("plant")
    finally:
        registry._extra["plant"].pop("tank", None)


def test_readme_study_built_in_python_runs(tmp_path):
    import nmpcbench as nb

    block = next(b for b in _python_blocks() if "nb.Study.build(" in b)
    block = block.replace('"results/mine"', repr(str(tmp_path / "mine")))
    ns: dict = {"nb": nb}
    exec(block, ns)
    assert len(ns["res"].runs) == 20 and (tmp_path / "mine" / "index.html").is_file()
