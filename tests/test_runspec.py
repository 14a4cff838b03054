"""The typed RunSpec: frozen, hashable, and its digest the one runs were always keyed by."""

import json
import pickle

import pytest

from nmpcbench.study.frozen import FrozenMap, freeze, thaw
from nmpcbench.study.runspec import PlantSpec, RunSpec, ScenarioSpec, canonical_json, digest

CSTR = PlantSpec.of("cstr", "6.5min", "gaussian", {"duration": 6.5})

#: (spec, digest). The digests were computed by the code before the spec was typed (commit
#: 60330cd, where RunSpec held JSON strings: ``plant=json.dumps({...}, sort_keys=True)`` and
#: so on, ``RunSpec.hash`` the SHA-256 of the JSON of ``asdict(spec)`` without the index and
#: without an empty scenario or model). Records, tuned.toml and the committed baselines are
#: keyed by them, so they must never change.
PINNED = [
    (RunSpec(variant="CSTR 6.5 min", controller="PID", seed=7, index=7, plant=CSTR,
             controller_name="pid", params=FrozenMap({"gains": "paper", "kp": [1.0, 2]}),
             band=None, tail=0.25, convention="sum"), "0529161c860d9994"),
    (RunSpec(variant="VdV", controller="NMPC+EKF x", seed=10003, index=3,
             plant=PlantSpec.of("van_de_vusse", None, "uniform",
                                {"criteria": ("cB",), "preview": 10, "sigma_v": 0.5}),
             controller_name="nmpc",
             params=FrozenMap({"estimator": "ekf", "weights": {"q": [1, 2], "r": 0.5},
                               "flag": True, "none": None}),
             band=(0.005, 0.01), tail=0.5, convention="integral", imports=("mypkg.extra",),
             scenario=ScenarioSpec.of({"k0": {"rel_std": 0.1}},
                                      [{"kind": "step", "on": "input", "index": 0,
                                        "time": 2.0, "value": -5.0}]),
             model=FrozenMap({"method": "rk4", "substeps": 2})), "f4c5ebafedb5c2e3"),
    # the first with integer gains: another run (JSON tells 1 from 1.0), and the index is
    # not part of the digest
    (RunSpec(variant="CSTR 6.5 min", controller="PID", seed=7, index=0, plant=CSTR,
             controller_name="pid", params=FrozenMap({"gains": "paper", "kp": [1, 2]}),
             band=None, tail=0.25, convention="sum"), "a227925b4ddc155c"),
]


@pytest.mark.parametrize(("spec", "expected"), PINNED, ids=["plain", "everything", "ints"])
def test_digest_is_the_one_records_were_keyed_by(spec, expected):
    assert digest(spec) == spec.hash == expected


def test_a_spec_is_hashable_equal_by_value_and_survives_pickling():
    spec = PINNED[1][0]
    again = pickle.loads(pickle.dumps(spec))  # as workers receive it
    assert again == spec and hash(again) == hash(spec) and again.hash == spec.hash
    same = RunSpec(**{**spec.__dict__, "params": FrozenMap(dict(reversed(
        list(thaw(spec.params).items()))))})  # another key order: the same run
    assert same == spec and len({spec, same, again}) == 1


@pytest.mark.parametrize(("a", "b"), [(1, 1.0), (1, True), (0, False), ([1], [1.0]),
                                      ({"x": 1}, {"x": 1.0})])
def test_values_json_tells_apart_are_different_runs(a, b):
    """Python has 1 == 1.0 == True; a cached loop must not be shared by such parameters."""
    pa, pb = FrozenMap({"k": a}), FrozenMap({"k": b})
    assert pa != pb
    assert json.dumps(thaw(pa)) != json.dumps(thaw(pb))
    spec = PINNED[0][0]
    assert (RunSpec(**{**spec.__dict__, "params": pa}).hash
            != RunSpec(**{**spec.__dict__, "params": pb}).hash)


def test_freeze_and_thaw_are_the_json_round_trip():
    value = {"b": [1, (2.5, {"z": None, "a": True})], "a": {"y": "s", "x": [[]]}}
    assert thaw(freeze(value)) == json.loads(json.dumps(value, sort_keys=True))
    assert list(thaw(freeze(value))) == ["a", "b"]  # sorted keys, as the JSON form had them
    with pytest.raises(AttributeError):
        FrozenMap({"a": 1})._items = ()  # type: ignore[misc]
    with pytest.raises(TypeError):
        FrozenMap({"a": 1})["a"] = 2  # type: ignore[index]


def test_canonical_json_leaves_out_the_index_and_empty_parts():
    d = json.loads(canonical_json(PINNED[0][0]))
    assert "index" not in d and "scenario" not in d and "model" not in d
    assert json.loads(d["plant"]) == {"name": "cstr", "case": "6.5min", "noise": "gaussian",
                                      "overrides": {"duration": 6.5}}
    full = json.loads(canonical_json(PINNED[1][0]))
    assert json.loads(full["scenario"])["mismatch"] == {"k0": {"rel_std": 0.1}}
    assert json.loads(full["model"]) == {"method": "rk4", "substeps": 2}
