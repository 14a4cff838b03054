"""A study changes a plant's shipped constraints (``overrides = { constraints = {...} }``):
a bound moved, a kind changed, one added on a signal without one, one removed; bad input is
refused at load with one line."""

import math
import textwrap

import pytest

import nmpcbench as nb
from nmpcbench.cli import main
from nmpcbench.core.errors import ConfigError


def test_change_add_and_remove():
    base = nb.create_plant("van_de_vusse")
    hard_T = next(c for c in base.constraints if c.signal == "T" and c.kind == "hard")
    p = nb.create_plant("van_de_vusse", constraints={"T": {"max": 135.0, "kind": "hard"}})
    moved = next(c for c in p.constraints if c.signal == "T" and c.kind == "hard")
    assert moved.upper == 135.0 and moved.lower == hard_T.lower
    assert len(p.constraints) == len(base.constraints)
    cb = nb.create_plant("van_de_vusse", constraints={"cB": {"min": 0.5}})
    added = next(c for c in cb.constraints if c.signal == "cB")
    assert added.lower == 0.5 and math.isinf(added.upper) and added.kind == "soft"
    assert added.unit == next(s.unit for s in cb.states if s.name == "cB")
    none = nb.create_plant("van_de_vusse", constraints={"T": "none"})
    assert all(c.signal != "T" for c in none.constraints)


@pytest.mark.parametrize("bad, match", [
    ({"Tx": {"max": 1.0}}, "no state or output 'Tx'"),
    ({"T": {"maximum": 1.0}}, "unknown keys"),
    ({"T": {"kind": "firm"}}, "kind"),
    ({"T": {"min": 130.0, "max": 120.0, "kind": "soft"}}, "constraint on 'T'"),
])
def test_bad_changes_are_refused(bad, match):
    with pytest.raises(ConfigError, match=match):
        nb.create_plant("van_de_vusse", constraints=bad)


def test_from_a_study_file(tmp_path, capsys):
    study = textwrap.dedent("""
        [study]
        name = "con"
        runs = 1
        [[variant]]
        label = "VdV"
        plant = "van_de_vusse"
        duration = 0.05
        overrides = { constraints = { T = { max = 135.0, kind = "hard" } } }
        [[controller]]
        label = "hold"
        name = "hold"
    """)
    (tmp_path / "s.toml").write_text(study)
    res = nb.run_study(tmp_path / "s.toml", tmp_path / "out", workers=1, plots=False)
    assert res.runs.shape[0] == 1
    recorded = {c["key"]: c for c in res.records[0]["plant"]["constraints"]}
    assert recorded["T_hard"]["upper"] == 135.0  # the run used the changed constraint
    (tmp_path / "bad.toml").write_text(study.replace('T = { max', 'Tq = { max'))
    assert main(["run", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no state or output 'Tq'" in err[0]


def test_constraints_and_scenario_fields_are_validated_together():
    # the initial state moved above the shipped hard bound, which the same override relaxes
    p = nb.create_plant("cstr", x0=[0.06, 475.0], constraints={"T": {"max": 480.0,
                                                                      "kind": "hard"}})
    assert p.x0[1] == 475.0
    with pytest.raises(ConfigError, match=r"constraints\.T\.max = 'abc': give a number"):
        nb.create_plant("cstr", constraints={"T": {"max": "abc"}})
    with pytest.raises(ConfigError, match=r"constraints\.T\.max = True"):
        nb.create_plant("cstr", constraints={"T": {"max": True}})
