"""Bad input fails before anything runs or is written: one line naming the input and the fix,
exit code 2, no traceback. One row per input a user has tried."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from bad_input_helpers import assert_refused_at_load

import nmpcbench as nb
from nmpcbench.cli import main

ROOT = Path(__file__).resolve().parents[1]

STUDY = """
[study]
runs = 2
[[variant]]
label = "CSTR"
plant = "cstr"
{variant}
[[controller]]
label = "PID"
name = "pid"
{controller}
"""


def _study(tmp_path, variant="", controller=""):
    path = tmp_path / "bad.toml"
    if "duration" not in variant:
        variant += "\nduration = 0.5"
    path.write_text(textwrap.dedent(STUDY.format(variant=variant, controller=controller)))
    return path


#: (variant lines, controller lines, what the one line must say)
BAD_STUDIES = [
    ("overrides = { C_ref = 5.0 }", "", r"variant\[0\].*set point \{'C': 5.0\} lies outside the "
     r"plausible state box"),
    ("overrides = { C_ref = nan }", "", r"C_ref = nan must be a finite number"),
    ("overrides = { k0 = nan }", "", r"k0 = nan must be a finite number"),
    ("overrides = { x0 = [0.1, nan] }", "", r"x0 .*NaN"),
    ("", "params = { kp = nan }", r"controller\[0\].params.kp = nan must be a finite number"),
    ("", "params = { kp = inf }", r"kp = inf must be a finite number"),
    ("", "params = { estimator_params = { q_scale = nan } }",
     r"estimator_params.q_scale = nan must be a finite number"),
    ("duration = -1.0", "", r"variant\[0\].duration = -1.0: give the simulated time"),
    ("", "params = { kp = -1.0, gains = \"paper\", derivative = \"future\" }",
     r"derivative = 'future' must be one of"),
    ("", "name2 = 1", r"controller\[0\].name2: unknown key"),
    ("band = [0.0]", "", r"variant\[0\].band = \(0.0,\): give one positive band"),
    ("mismatch = { k00 = { rel_std = 0.1 } }", "", r"variant\[0\].mismatch.k00: plant 'cstr' "
     r"has no parameter 'k00' \(did you mean 'k0'\?\)"),
    ("mismatch = { k0 = { rel_std = 0.1, rel = 0.2 } }", "",
     r"variant\[0\].mismatch.k0.rel_std, rel: give exactly one of"),
    ("mismatch = { k0 = { gauss = 0.1 } }", "", r"variant\[0\].mismatch.k0.gauss: unknown key"),
    ("mismatch = { k0 = { rel_std = -0.1 } }", "", r"mismatch.k0.rel_std = -0.1: give a spread"),
    ("mismatch = { k0 = 0.1 }", "", r"variant\[0\].mismatch.k0: must be a table"),
    ("mismatch = { switch_times = { rel = 0.1 } }", "", r"mismatch.switch_times = \(5.0, 10.0\)"
     r": mismatch applies to real-valued parameters"),
    ('disturbances = [{ kind = "bump", on = "input", index = 0 }]', "",
     r"variant\[0\].disturbances\[0\].kind = 'bump' must be one of"),
    ('disturbances = [{ kind = "step", on = "input", index = 3, value = 1.0 }]', "",
     r"variant\[0\].disturbances\[0\].index = 3: plant cstr has 1 inputs \['qc'\]"),
    ('disturbances = [{ kind = "step", on = "state", index = 0 }]', "",
     r"disturbances\[0\].value: missing; a step disturbance needs value"),
    ('disturbances = [{ kind = "step", on = "input", index = 0, value = 1.0, end = 0.3 }]', "",
     r"end = 0.3: a step disturbance does not take it .*a step with an end is a pulse"),
    ('disturbances = [{ kind = "pulse", on = "input", index = 0, value = 1.0, time = 9.0, '
     'end = 10.0 }]', "", r"disturbances\[0\].time = 9.0: the run ends at 0.5 min"),
    ('disturbances = [{ kind = "noise", on = "input", index = 0, std = 1.0, '
     'correlation = 1.0 }]', "", r"correlation = 1.0: give an AR\(1\) coefficient in \[0, 1\)"),
    ('disturbances = [{ kind = "ramp", on = "input", index = 0, slope = 1.0, tme = 1.0 }]', "",
     r"disturbances\[0\].tme: unknown key \(did you mean 'time'\?\)"),
]

#: controllers whose bad parameters only their Config or their build can see
BAD_CONTROLLERS = [
    ('name = "nmpc"\nparams = { horizon = 0 }', r"controller 'N' \(nmpc\).*horizon = 0 must be "
     "an integer >= 1"),
    ('name = "nmpc"\nparams = { q = -1.0 }', r"q = -1.0 must be finite and >= 0"),
    ('name = "mppi"\nparams = { samples = -3 }', r"samples = -3 must be an integer >= 2"),
    ('name = "nmpc"\nparams = { horizon = 100000 }', r"variant 'CSTR', controller 'N': nmpc: "
     r"horizon = 100000 would build"),

]


@pytest.mark.parametrize("variant,controller,match", BAD_STUDIES)
def test_bad_study_fails_at_load_with_one_line(tmp_path, capsys, variant, controller, match):
    path = _study(tmp_path, variant, controller)
    assert_refused_at_load(path, tmp_path / "out", capsys, match)


@pytest.mark.parametrize("controller,match", BAD_CONTROLLERS)
def test_bad_controller_fails_at_load(tmp_path, capsys, controller, match):
    path = tmp_path / "bad.toml"
    path.write_text(textwrap.dedent(f"""
        [study]
        runs = 2
        [[variant]]
        label = "CSTR"
        plant = "cstr"
        [[controller]]
        label = "N"
        {controller}
        """))
    with pytest.raises(nb.ConfigError, match=match):
        nb.load_study(path)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and not out.exists()


PLUGIN = """
import casadi as ca, numpy as np
import nmpcbench as nb

def make(case="default", noise="gaussian"):
    x, u = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    return nb.Plant(name="tank_t", case=case, problem_id="tank_t", description="tank",
                    states=(nb.Signal("level", "m"),), inputs=(nb.Signal("q", "m/s"),),
                    outputs=(nb.Signal("level_meas", "m"),),
                    f=ca.Function("f", [x, u], [-x + u]), h=ca.Function("h", [x], [x]),
                    G=np.ones((1, 1)), process_noise=nb.NoiseModel(noise, (0.01,)),
                    measurement_noise=nb.NoiseModel(noise, (0.05,)), u_min=[0.0],
                    u_max=[2.0], x_min=[-1.0], x_max=[3.0], dt=0.1, duration=5.0, x0=[0.0],
                    u0=[0.0], x_hat0=[0.0], P0=[0.1], time_unit="s",
                    reference=nb.Reference.constant((0,), 1.0, report_unit="m"))

nb.register_plant(nb.PlantEntry(name="tank_t", make=make, cases={"default": "step"},
                                summary="test tank"))
"""


def test_controller_defaults_missing_for_a_user_plant_fail_at_load(tmp_path, monkeypatch):
    """Every controller builds on a user's plant with defaults from the plant; a table default
    the plant lacks (asked for explicitly) fails at load, naming what to set."""
    (tmp_path / "tank_plugin_t.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    path = tmp_path / "s.toml"
    cases = [(name, "{}") for name in ("nmpc", "pid", "cacc", "mppi", "pfmpc", "lqr", "hold",
                                        "steady")] + [("pid", '{ gains = "tuned" }')]
    for name, params in cases:
        path.write_text(textwrap.dedent(f"""
            [study]
            imports = ["tank_plugin_t"]
            [[variant]]
            plant = "tank_t"
            [[controller]]
            name = "{name}"
            params = {params}
            """))
        if "tuned" in params:
            with pytest.raises(nb.ConfigError, match="tank_t.*set kp, ki and kd"):
                nb.load_study(path)
        else:
            nb.load_study(path)


#: (argv, what stderr must say); argparse errors end with "error: ..." on the last line
BAD_COMMANDS = [
    (["simulate", "--plant", "cstr", "--controller", "pid", "--seed", "-1"],
     "-1 is negative; give a seed >= 0"),
    (["simulate", "--plant", "cstr", "--controller", "pid", "--seed", "x"], "not an integer"),
    (["tune", "pid", "--plant", "cstr", "--seed", "-1"], "give a seed >= 0"),
    (["tune", "pid", "--plant", "cstr", "--range", "kp=abc"], "write KEY=LOW:HIGH"),
    (["tune", "pid", "--plant", "cstr", "--range", "kp=3:1"], "LOW < HIGH"),
    (["simulate", "--plant", "cstr", "--controller", "pid", "--duration", "nan"],
     "finite number > 0"),
    (["simulate", "--plant", "cstr", "--controller", "pid", "--set", "plant.C_ref=5"],
     "outside the plausible state box"),
    (["simulate", "--plant", "cstr", "--controller", "pid", "--set", "kp=nan"],
     "kp = nan must be a finite number"),
    (["simulate", "--plant", "cstr", "--controller", "pid", "--set", "plant.k0=nan"],
     "k0 = nan must be a finite number"),
]


@pytest.mark.parametrize("argv,match", BAD_COMMANDS, ids=lambda a: " ".join(a) if
                         isinstance(a, list) else None)
def test_bad_command_line_gives_one_line(capsys, argv, match):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors (usage line + one error line)
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert match in err[-1] and "Traceback" not in "\n".join(err), err


def test_run_with_zero_workers_writes_nothing(tmp_path, capsys):
    path = _study(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["run", str(path), "--out", str(tmp_path / "out"), "--workers", "0"])
    assert exc.value.code == 2 and "give 1 or more" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    with pytest.raises(nb.ConfigError, match="workers = 0"):
        nb.run_study(nb.load_study(path), tmp_path / "out", workers=0)
    assert not (tmp_path / "out").exists()


def test_unexpected_errors_are_one_line_with_a_debug_hint(capsys, monkeypatch):
    import nmpcbench.cli as cli

    def boom(args):
        raise ZeroDivisionError("division by zero\nmore detail")

    monkeypatch.setattr(cli, "cmd_list", boom)
    assert cli.main(["list"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: unexpected ZeroDivisionError: division by zero (rerun with --debug "
                   "for the traceback)"]
    with pytest.raises(ZeroDivisionError):
        cli.main(["list", "--debug"])


def _plant_args(**over):
    x = nb.Signal("x", "m")
    import casadi as ca

    xs, us = ca.SX.sym("x", 1), ca.SX.sym("u", 1)
    args = dict(name="t", case="c", problem_id="t", description="", states=(x,),
                inputs=(nb.Signal("u", "m/s"),), outputs=(x,),
                f=ca.Function("f", [xs, us], [-xs + us]), h=ca.Function("h", [xs], [xs]),
                G=np.ones((1, 1)), process_noise=nb.NoiseModel("gaussian", (0.01,)),
                measurement_noise=nb.NoiseModel("gaussian", (0.01,)), u_min=[0.0], u_max=[1.0],
                x_min=[-1.0], x_max=[2.0], dt=0.1, duration=1.0, x0=[0.0], u0=[0.0],
                x_hat0=[0.0], P0=[0.1], time_unit="s",
                reference=nb.Reference.constant((0,), 1.0))
    args.update(over)
    return args


@pytest.mark.parametrize("over,match", [
    ({"G": np.ones((2, 1))}, r"G has shape \(2, 1\) but must be an \(n, nw\) = \(1, nw\)"),
    ({"G": np.ones((1, 2))}, r"process noise has 1 components but G has 2 columns"),
    ({"h": lambda x: x}, r"h is a function, not a CasADi Function"),
    ({"f": "dx/dt = -x"}, r"f is a str, not a CasADi Function"),
    ({"reference": nb.Reference.constant((0,), 5.0)}, r"set point \{'x': 5.0\} lies outside"),
    ({"x0": [float("nan")]}, r"x0 .*NaN"),
])
def test_plant_checks_its_definition(over, match):
    with pytest.raises(nb.ConfigError, match=match):
        nb.Plant(**_plant_args(**over))


def test_plant_checks_function_sizes():
    import casadi as ca

    xs = ca.SX.sym("x", 2)
    with pytest.raises(nb.ConfigError, match=r"h takes inputs of sizes \[2\].*must be h\(x\[1\]\)"):
        nb.Plant(**_plant_args(h=ca.Function("h", [xs], [xs[0]])))
    with pytest.raises(nb.ConfigError, match="finite numbers"):
        nb.Reference.constant((0,), float("nan"))


def test_malformed_study_returns_quickly_in_a_fresh_process(tmp_path):
    """The whole command (interpreter start, imports, validation) on a bad study."""
    path = _study(tmp_path, "overrides = { C_ref = 5.0 }")
    proc = subprocess.run([sys.executable, "-m", "nmpcbench.cli", "run", str(path), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "outside the plausible state box" in proc.stderr
