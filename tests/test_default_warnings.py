"""The warning of ``nmpcbench run`` for cells whose default-parameter controller saturates in
more than half of its steps or fails in half of its runs (nmpcbench.study.default_check)."""

import textwrap

import numpy as np

from nmpcbench.cli import main
from nmpcbench.study.default_check import (
    cell_warning,
    default_warnings,
    saturation,
    uses_defaults,
)


def _rec(outcome="success", steps=0, of=10, params=None, name="pid", label="PID", variant="v"):
    return {"variant": variant, "controller": label, "controller_name": name,
            "params": params or {}, "outcome": outcome,
            "saturation": {"steps": steps, "of": of}}


def test_saturation_counts_the_steps_at_a_bound():
    u = np.array([[0.0, 1.0], [2.0, 0.5], [-2.0, 0.0], [1.9999, 3.0 - 1e-12], [2.0, 2.0]])
    assert saturation(u, [-2.0, -3.0], [2.0, 3.0]) == {"steps": 4, "of": 5}
    assert saturation(u, [-2.0, -3.0], [2.0, 3.0], steps=2) == {"steps": 1, "of": 2}


def test_uses_defaults_only_without_tuning_parameters():
    assert uses_defaults("pid", {}) and uses_defaults("cacc", {"variant": "robust"})
    assert uses_defaults("lqr", {"estimator": "ukf"})
    assert not uses_defaults("pid", {"kp": 2.0})
    assert not uses_defaults("hold", {})  # nothing to tune: a baseline, not a default


def test_cell_warning_thresholds():
    assert cell_warning([_rec()] * 4) is None
    # fails in half of its runs
    two_of_four = [_rec("off_target")] * 2 + [_rec()] * 2
    line = cell_warning(two_of_four)
    assert line is not None and "failed 2 of 4 runs" in line and 'tune = "default"' in line
    assert cell_warning([_rec("off_target")] + [_rec()] * 3) is None  # one in four
    # saturates in more than half of its steps, every run a success
    assert "saturated in 60 %" in cell_warning([_rec(steps=6)] * 3)
    assert cell_warning([_rec(steps=5)] * 3) is None  # exactly half: not more
    # tuned parameters: no warning whatever happens
    assert cell_warning([_rec("diverged", params={"kp": 1.0})] * 3) is None
    recs = ([_rec("off_target", label="A")] * 2 + [_rec(label="B")] * 2
            + [_rec("off_target", label="A", variant="w")])
    lines = default_warnings(recs)
    assert len(lines) == 2 and "A on v" in lines[0] and "A on w" in lines[1]


STUDY = """
[study]
name = "defaults"
runs = 2
imports = ["study_helpers"]

[[variant]]
label = "CSTR 1 min"
plant = "cstr"
duration = 1.0
band = 1e-9

[[controller]]
label = "dither default"
name = "dither"

[[controller]]
label = "dither tuned"
name = "dither"
params = { amplitude = 1.0 }
"""


def test_run_prints_one_warning_per_failing_default_cell(tmp_path, capsys):
    path = tmp_path / "defaults.toml"
    path.write_text(textwrap.dedent(STUDY))
    out = tmp_path / "res"
    assert main(["run", str(path), "--out", str(out), "--workers", "1", "--quiet",
                 "--no-plots"]) == 0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("warning:")]
    # no run holds a band of 1e-9 mol/l: the default cell warns, the same controller with a
    # parameter given does not
    assert len(lines) == 1, err
    assert lines[0].startswith("warning: dither default on CSTR 1 min runs with default")
    assert "failed 2 of 2 runs" in lines[0] and 'tune = "default"' in lines[0]
