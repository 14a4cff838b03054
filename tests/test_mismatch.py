"""Model mismatch: per-run draws from the run seed alone (paired across controllers,
reproducible, one stream per parameter), exact fixed offsets, the controller's nominal model,
and the drawn values in the records and in ``load_results(...).runs``."""

import textwrap

import numpy as np
import pytest
import robust_helpers  # noqa: F401 (registers lin_t)
from conftest import ConstantController

import nmpcbench as nb
from nmpcbench.core import mismatch
from nmpcbench.core.mismatch import ParameterLaw
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_plant
from nmpcbench.study.load import load_study
from nmpcbench.study.runner import expand, plant_of, run_study, true_plant_of

STUDY = """
[study]
runs = 4
seed = 10
imports = ["robust_helpers", "study_helpers"]
[[variant]]
label = "nominal"
plant = "lin_t"
[[variant]]
label = "mismatched"
plant = "lin_t"
mismatch = {{ a = {{ rel_std = 0.2 }}, b = {law_b} }}
[[controller]]
label = "A"
name = "dither"
params = {{ amplitude = 0.1 }}
[[controller]]
label = "B"
name = "dither"
params = {{ amplitude = 0.3, kp = 1.0 }}
"""


def _write(tmp_path, law_b="{ offset = 0.25 }", name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(STUDY.format(law_b=law_b)))
    return path


def test_draws_are_paired_across_controllers_and_reproducible(tmp_path):
    study = load_study(_write(tmp_path))
    run_study(study, tmp_path / "out", workers=1, progress=False)
    res = nb.load_results(tmp_path / "out")
    df = res.runs
    mis = df[df.variant == "mismatched"]
    a = mis.pivot(index="seed", columns="controller", values="mismatch_a")
    assert np.array_equal(a["A"], a["B"])  # every controller of a seed faces the same plant
    assert a["A"].nunique() == 4  # a new draw per seed
    assert np.allclose(mis["mismatch_b"], 2.25)  # offset 0.25 on b = 2
    assert df[df.variant == "nominal"]["mismatch_a"].isna().all()
    # the same values again in another folder, and from the draw function alone
    run_study(load_study(_write(tmp_path)), tmp_path / "again", workers=1, progress=False)
    again = nb.load_results(tmp_path / "again").runs
    assert np.array_equal(again["mismatch_a"].to_numpy(), df["mismatch_a"].to_numpy(),
                          equal_nan=True)
    law = {"a": ParameterLaw(rel_std=0.2)}
    for seed in range(10, 14):
        assert mismatch.draw(law, {"a": -1.0}, seed)["a"] == a.loc[seed, "A"]
    # the run saw that plant: meta records the true parameters that differ
    rec = next(r for r in res.records if r["variant"] == "mismatched")
    assert rec["meta"]["true_params"] == rec["mismatch"]


def test_streams_are_per_parameter_and_apart_from_the_noise():
    nominal = {"a": -1.0, "b": 2.0}
    one = mismatch.draw({"a": ParameterLaw(rel_std=0.1)}, nominal, 5)
    two = mismatch.draw({"b": ParameterLaw(std=0.3), "a": ParameterLaw(rel_std=0.1)},
                        nominal, 5)
    assert one["a"] == two["a"]  # adding a law on b leaves a's draw alone
    z = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(0, 0))).standard_normal()
    assert one["a"] != pytest.approx(-1.0 * (1 + 0.1 * z))  # not the plant noise's stream
    u = mismatch.draw({"a": ParameterLaw(uniform=(-3.0, -2.0))}, nominal, 7)["a"]
    assert -3.0 <= u <= -2.0
    r = mismatch.draw({"a": ParameterLaw(rel_uniform=0.5)}, nominal, 7)["a"]
    assert -1.5 <= r <= -0.5


def test_fixed_laws_give_exactly_that_parameter_and_the_run_follows_it():
    nominal = {"a": -1.0, "b": 2.0}
    assert mismatch.draw({"a": ParameterLaw(offset=0.5)}, nominal, 0) == {"a": -0.5}
    assert mismatch.draw({"b": ParameterLaw(rel=-0.25)}, nominal, 0) == {"b": 1.5}
    assert mismatch.draw({"b": ParameterLaw(value=3.0)}, nominal, 3) == {"b": 3.0}
    plant = create_plant("lin_t")
    true = create_plant("lin_t", a=-0.5)
    ctrl = ConstantController([0.5], needs_true_state=True)
    loop = ClosedLoop(plant, ctrl)
    run = loop.run(0, true_plant=true)
    x = [1.0]
    for _ in range(run.n_steps):  # Euler with the true a = -0.5
        x.append(x[-1] + 0.1 * (-0.5 * x[-1] + 2.0 * 0.5))
    assert np.allclose(run.x[:, 0], x, rtol=1e-14)
    assert loop.problem.model.plant.params["a"] == -1.0  # the controller's model is nominal
    nominal_run = loop.run(0)  # and the loop still runs its own plant afterwards
    assert nominal_run.x[1, 0] == pytest.approx(1.0 + 0.1 * (-1.0 + 1.0))


def test_runner_shares_the_nominal_loop_and_builds_the_true_plant_per_draw(tmp_path):
    study = load_study(_write(tmp_path, law_b="{ rel = 0.1 }"))
    specs = [s for s in expand(study) if s.variant == "mismatched" and s.controller == "A"]
    plants = [true_plant_of(s, plant_of(s)) for s in specs]
    assert all(p.params["b"] == pytest.approx(2.2) for p, _ in plants)
    assert len({id(p) for p, _ in plants}) == 4  # a is random: a plant per seed
    nominal = next(s for s in expand(study) if s.variant == "nominal")
    assert true_plant_of(nominal, plant_of(nominal)) == (None, {})
    assert specs[0].plant == nominal.plant  # the same cell key: one built loop for both
    assert specs[0].scenario and not nominal.scenario


def test_a_refused_draw_fails_at_load_for_the_first_seed_and_is_an_error_run_later(tmp_path):
    """A Gaussian law can draw a value the plant refuses (here a negative noise intensity):
    for the first seed the study fails at load; for a later one that run is recorded as an
    error with the reason, and the study goes on."""
    law = {"sigma_w": ParameterLaw(std=0.01)}
    sign = [mismatch.draw(law, {"sigma_w": 0.0}, s)["sigma_w"] >= 0 for s in range(40)]
    good = next(s for s in range(39) if sign[s] and not sign[s + 1])
    path = tmp_path / "s.toml"
    body = textwrap.dedent("""
        [study]
        runs = {runs}
        seed = {seed}
        imports = ["robust_helpers", "study_helpers"]
        [[variant]]
        plant = "lin_t"
        mismatch = {{ sigma_w = {{ std = 0.01 }} }}
        [[controller]]
        name = "dither"
        """)
    path.write_text(body.format(runs=1, seed=good + 1))
    with pytest.raises(nb.ConfigError, match=f"true plant of seed {good + 1}.*noise std"):
        load_study(path)
    path.write_text(body.format(runs=2, seed=good))
    run_study(load_study(path), tmp_path / "out", workers=1, progress=False)
    recs = {r["seed"]: r for r in nb.load_results(tmp_path / "out").records}
    assert recs[good]["status"] == "ok"
    assert recs[good + 1]["status"] == "error"
    assert "true plant drawn for this seed was refused" in recs[good + 1]["message"]
