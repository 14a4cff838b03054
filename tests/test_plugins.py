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
        # read, not dry-run: the run builds every cell (test_config dry-runs the quick study)
        s = nb.load_study(study, runs=1, build=False)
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


def test_the_framework_exports_what_third_party_plugins_need():
    """Plugins import the shared pieces from nmpcbench; the old homes in the shipped plugin
    package still give the same objects."""
    import importlib

    import nmpcbench as nb
    from nmpcbench.core.constraints import Constraint
    from nmpcbench.core.disturbance import Disturbance
    from nmpcbench.core.outcome import FailureMode
    from nmpcbench.study.results import load_results
    from nmpcbench.study.spec import Study
    from nmpcbench.study.summary import Summary

    assert (nb.Constraint, nb.FailureMode, nb.Disturbance, nb.Study, nb.Summary) == (
        Constraint, FailureMode, Disturbance, Study, Summary)
    assert nb.load_results is load_results
    assert {"Constraint", "FailureMode", "Disturbance", "Study", "Summary", "load_results",
            "Estimating", "PlantInfo"} <= set(dir(nb)) == set(nb.__all__)
    moved = {"estimating": ("nmpcbench.plugins.estimating", "Estimating"),
             "validation": ("nmpcbench.plugins.validation", "in_range"),
             "weights": ("nmpcbench.plugins.weights", "physical_weights"),
             "limits": ("nmpcbench.compute.limits", "check_horizon")}
    for old, (new, name) in moved.items():
        shim = importlib.import_module(f"nmpcbench.controllers.{old}")
        assert getattr(shim, name) is getattr(importlib.import_module(new), name)
        assert set(shim.__all__) <= set(vars(importlib.import_module(new)))


def _tank_study(tmp_path, module: str):
    import textwrap

    (tmp_path / f"{module}.py").write_text(
        _python_blocks()[0]
        + "\nfrom nmpcbench.plugins.registry import register_plant as _r\n_r(ENTRY)\n")
    study = tmp_path / "s.toml"
    study.write_text(textwrap.dedent(f"""
        [study]
        name = "tankres"
        runs = 2
        imports = ["{module}"]
        [[variant]]
        label = "tank"
        plant = "tank"
        [[controller]]
        label = "hold"
        name = "hold"
    """))
    return study


def test_results_of_a_runtime_plugin_read_where_the_plugin_is_absent(tmp_path, monkeypatch):
    """The records carry their plant's typed description: a process that cannot import the
    plugin that registered the plant reads the folder -- the trajectories with their units,
    the summary with the input units -- and never tries to import it."""
    import json
    import os
    import subprocess
    import sys

    import nmpcbench as nb

    (tmp_path / "src").mkdir()
    study = _tank_study(tmp_path / "src", "tank_absent_mod")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    try:
        nb.run_study(study, tmp_path / "res", workers=1, progress=False, plots=False)
    finally:
        registry._extra["plant"].pop("tank", None)
        sys.modules.pop("tank_absent_mod", None)
    (tmp_path / "src" / "tank_absent_mod.py").unlink()  # the plugin is gone
    script = f"""
import importlib.util, json, sys
import nmpcbench as nb
from nmpcbench.plugins import registry
assert importlib.util.find_spec("tank_absent_mod") is None
res = nb.load_results({str(tmp_path / "res")!r})
traj = res.trajectories("tank", "hold", 1)
comp = res.summary.comparison("tank")
print(json.dumps({{"columns": list(traj.columns), "index": traj.index.name, "rows": len(traj),
                  "level0": float(traj["level [m]"].iloc[0]),
                  "input_units": list(comp.input_units), "dt": comp.dt,
                  "time_unit": comp.time_unit, "ise": res.runs["ISE"].tolist(),
                  "registered": "tank" in registry.names("plant"),
                  "imported": "tank_absent_mod" in sys.modules}}))
"""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          cwd=tmp_path, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    got = json.loads(done.stdout.strip().splitlines()[-1])
    assert got["columns"] == ["level [m]", "level_hat [m]", "level_meas [m]", "q [m/s]",
                              "level_ref [m]"]
    assert got["index"] == "t [s]" and got["rows"] == 51 and got["level0"] == 0.0
    assert got["input_units"] == ["m/s"] and got["dt"] == 0.1 and got["time_unit"] == "s"
    here = nb.load_results(tmp_path / "res")  # the same numbers as read in this process
    assert got["ise"] == here.runs["ISE"].tolist() and len(got["ise"]) == 2
    assert not got["registered"] and not got["imported"]


def test_results_written_before_records_carried_the_plant_read_through_the_registry(
        tmp_path, monkeypatch):
    """An older folder (records without ``plant``) still reads: the plant is rebuilt from the
    registry after importing the study's ``imports``, with the same units and numbers."""
    import json
    import sys

    import nmpcbench as nb

    study = _tank_study(tmp_path, "tank_old_mod")
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        nb.run_study(study, tmp_path / "res", workers=1, progress=False, plots=False)
        new = nb.load_results(tmp_path / "res")
        for js in (tmp_path / "res" / "runs").rglob("*.json"):  # as an older version wrote
            rec = json.loads(js.read_text())
            plant = rec.pop("plant")
            rec.update(state_names=[s["name"] for s in plant["states"]],
                       state_units=[s["unit"] for s in plant["states"]],
                       report_unit=plant["report_unit"], time_unit=plant["time_unit"],
                       unmeasured=plant["unmeasured"])
            rec["meta"]["plant"] = {"constraints": plant["constraints"], "u0": plant["u0"]}
            js.write_text(json.dumps(rec))
        registry._extra["plant"].pop("tank", None)  # as in a new session
        sys.modules.pop("tank_old_mod", None)
        old = nb.load_results(tmp_path / "res")
        traj = old.trajectories("tank", "hold", 0)
        assert "tank" in registry.names("plant")  # the fallback imported the plugin
        assert traj.equals(new.trajectories("tank", "hold", 0))
        assert old.summary.to_json() == new.summary.to_json()
    finally:
        registry._extra["plant"].pop("tank", None)


def test_readme_study_built_in_python_runs(tmp_path):
    import nmpcbench as nb

    block = next(b for b in _python_blocks() if "nb.Study.build(" in b)
    block = block.replace('"results/mine"', repr(str(tmp_path / "mine")))
    ns: dict = {"nb": nb}
    exec(block, ns)
    assert len(ns["res"].runs) == 20 and (tmp_path / "mine" / "index.html").is_file()
