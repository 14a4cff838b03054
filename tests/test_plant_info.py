"""The typed plant description runs carry: built once per plant, exact through JSON."""

import json

import numpy as np
import pytest

from nmpcbench.core.model import measured_states
from nmpcbench.core.plant_info import PlantInfo
from nmpcbench.plugins import registry


def _plants():
    for name in registry.names("plant"):
        for case in registry.plant_entry(name).cases:
            yield name, case


@pytest.mark.parametrize(("name", "case"), list(_plants()))
def test_description_is_exact_through_json_and_says_what_the_plant_says(name, case):
    plant = registry.create_plant(name, case)
    info = plant.info
    assert plant.info is info  # built once per plant
    back = PlantInfo.from_json(json.loads(json.dumps(info.to_json())))
    assert back == info
    assert info.state_names == tuple(s.name for s in plant.states)
    assert info.input_units == tuple(s.unit for s in plant.inputs)
    assert info.controlled == plant.reference.indices and info.dt == plant.dt
    assert np.array_equal(info.u0, plant.u0) and np.array_equal(info.x0, plant.x0)
    seen = set(measured_states(plant))
    want = () if plant.full_state else tuple(i for i in range(plant.n) if i not in seen)
    assert info.unmeasured == want
    assert [c["key"] for c in info.constraints] == [c.key for c in plant.constraints]


def test_an_overridden_plant_has_its_own_description(cstr):
    moved = cstr.with_overrides(dt=2 * cstr.dt, x0=cstr.x0 + 1e-3)
    assert moved.info.dt == 2 * cstr.dt and cstr.info.dt == cstr.dt
    assert moved.info.x0 == tuple(cstr.x0 + 1e-3)


def test_a_plant_without_a_band_or_preview_reads_back_from_strict_json(cstr):
    """No success band is an infinite one: written as null (strict JSON), read back as inf."""
    from dataclasses import replace

    free = replace(cstr, success_band=(), preview=None, _cache={})
    text = json.dumps(free.info.to_json(), allow_nan=False)
    back = PlantInfo.from_json(json.loads(text))
    assert back.success_band == (float("inf"),) and back.preview is None and back == free.info
