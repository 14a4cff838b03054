"""Bad tuning input fails at load, before anything runs or is written: one line naming the
input and the fix, exit code 2 (overlapping seeds, empty ranges, unknown tuned keys, a zero
budget, ``tune`` without ``[study.tuning]``, and their relatives)."""

import textwrap

import pytest
from bad_input_helpers import assert_refused_at_load

import nmpcbench as nb

STUDY = """
[study]
runs = 20
seed = 0
{tuning}
[[variant]]
label = "CSTR"
plant = "cstr"
duration = 0.5
[[controller]]
label = "PID"
name = "pid"
{controller}
"""

OK_TUNING = "[study.tuning]\nbudget = 6\nseeds = [10000, 10001]"

#: ([study.tuning] lines, controller lines, what the one line must say)
BAD = [
    ("[study.tuning]\nbudget = 6\nseeds = { start = 15, count = 3 }", 'tune = "default"',
     r"study.tuning.seeds: 15..17 overlap the evaluation seeds 0..19; tune on seeds apart"),
    ("[study.tuning]\nbudget = 6\nseeds = [30, 19]", 'tune = "default"',
     r"study.tuning.seeds: 19 overlap the evaluation seeds 0..19"),
    (OK_TUNING, "tune = { kp = [5.0, 5.0] }", r"controller\[0\].tune.kp = \[5.0, 5.0\]: an "
     r"empty range; give low < high"),
    (OK_TUNING, "tune = { kp = [50, 0.5] }", r"tune.kp = \[50, 0.5\]: an empty range"),
    (OK_TUNING, "tune = { kpp = [0.5, 50] }", r"controller\[0\].tune.kpp: not a tunable "
     r"parameter \(did you mean 'kp'\?\); valid ones are \[.*'kd'.*'kp'.*\]"),
    (OK_TUNING, "tune = { derivative = [1, 2] }", r"tune.derivative = \[1, 2\]: derivative "
     r"takes strings; list the choices"),
    (OK_TUNING, 'tune = { kp = ["a", "b"] }', r"tune.kp = \['a', 'b'\]: kp is a float field"),
    (OK_TUNING, 'tune = "defaults"', r"tune = 'defaults': write tune = \"default\""),
    (OK_TUNING, "params = { kp = 2.0 }\ntune = { kp = [0.5, 50] }",
     r"tune.kp: also given in params"),
    ("[study.tuning]\nbudget = 0", 'tune = "default"', r"study.tuning.budget = 0: give the "
     r"closed-loop runs per tuned controller"),
    ("[study.tuning]\nbudget = 2\nseeds = [10000, 10001, 10002]", 'tune = "default"',
     r"study.tuning.budget = 2: a candidate costs one run per seed: give a budget >= 3"),
    ("[study.tuning]\nbudget = 6\nmetric = \"ISEE\"", 'tune = "default"',
     r"study.tuning.metric = 'ISEE': not a tuning metric \(did you mean 'ISE'\?\)"),
    ("[study.tuning]\nbudget = 6\nsampler = \"cma\"", 'tune = "default"',
     r"study.tuning.sampler = 'cma' must be one of \['tpe', 'de', 'sobol'\]"),
    ("[study.tuning]\nbudget = 6\nseeds = { start = 10000 }", 'tune = "default"',
     r"study.tuning.seeds = \{'start': 10000\}: write \{ start = 10000, count = 3 \}"),
    ("[study.tuning]\nbudget = 6\nbudgett = 3", 'tune = "default"',
     r"study.tuning.budgett: unknown key \(did you mean 'budget'\?\)"),
    ("[study.tuning]\nbudget = 6\nracing = true", 'tune = "default"',
     r"study.tuning.racing = true: racing needs a success\+ metric \(it stops a candidate "
     r"once its failed seeds exceed the best score\), not 'ISE'; use metric = "
     r"\"success\+ISE\" or drop racing"),
    ("[study.tuning]\nbudget = 6\nracing = \"yes\"", 'tune = "default"',
     r"study.tuning.racing"),
    ("", 'tune = "default"', r"controller 'PID': tune is given but the study has no "
     r"\[study.tuning\] table"),
]


@pytest.mark.parametrize("tuning,controller,match", BAD)
def test_bad_tuning_fails_at_load_with_one_line(tmp_path, capsys, tuning, controller, match):
    path = tmp_path / "bad.toml"
    path.write_text(textwrap.dedent(STUDY.format(tuning=tuning, controller=controller)))
    assert_refused_at_load(path, tmp_path / "out", capsys, match)


def test_a_controller_without_a_declared_space_says_so(tmp_path):
    path = tmp_path / "hold.toml"
    path.write_text(textwrap.dedent(STUDY.format(tuning=OK_TUNING, controller="")
                                    ).replace('name = "pid"', 'name = "hold"\ntune = "default"'))
    with pytest.raises(nb.ConfigError, match=r"declares no search space \(tune_space\); give "
                       "the ranges"):
        nb.load_study(path)


def test_a_variant_may_not_fix_a_tuned_parameter(tmp_path):
    path = tmp_path / "fix.toml"
    path.write_text(textwrap.dedent(STUDY.format(tuning=OK_TUNING, controller='tune = '
                                                 '{ kp = [0.5, 50] }')).replace(
        'duration = 0.5', 'duration = 0.5\ncontroller_params = { PID = { kp = 3.0 } }'))
    with pytest.raises(nb.ConfigError, match=r"variant\[0\].controller_params.PID.kp: the "
                       "controller tunes it"):
        nb.load_study(path)


def test_runs_from_the_command_line_count_in_the_overlap(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(textwrap.dedent(STUDY.format(
        tuning="[study.tuning]\nbudget = 6\nseeds = { start = 25, count = 2 }",
        controller='tune = "default"')))
    assert nb.load_study(path).tuning.seeds == (25, 26)  # runs 0..19: apart
    with pytest.raises(nb.ConfigError, match=r"25..26 overlap the evaluation seeds 0..29"):
        nb.load_study(path, runs=30)
