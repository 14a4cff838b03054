"""The new plants' natural constraints, their listing and their shared conventions."""

import numpy as np
import pytest

from nmpcbench.cli import main
from nmpcbench.core.constraints import Constraint
from nmpcbench.core.errors import ConfigError
from nmpcbench.plants import bioreactor, cart_pole, quadruple_tank, van_de_vusse
from nmpcbench.plugins.registry import create_plant, plant_entry

MODULES = {"cart_pole": cart_pole, "van_de_vusse": van_de_vusse,
           "quadruple_tank": quadruple_tank, "bioreactor": bioreactor}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_constraints_are_declared_for_every_case_and_fit_the_box(name):
    module = MODULES[name]
    assert set(module.CONSTRAINTS) == set(plant_entry(name).cases)
    for case, bounds in module.CONSTRAINTS.items():
        plant = create_plant(name, case)
        assert [c.key for c in plant.constraints] == [b.key for b in bounds]  # wired in
        kinds = {b.kind for b in bounds}
        assert "hard" in kinds
        for b in bounds:
            i = [s.name for s in plant.states].index(b.signal)
            assert b.unit == plant.states[i].unit
            # the box is at least as wide as every bound, so a violation is seen in the run
            assert plant.x_min[i] <= b.lower or not np.isfinite(b.lower)
            assert b.upper <= plant.x_max[i] or not np.isfinite(b.upper)
            if b.kind == "hard":  # the initial state is safe
                assert b.lower <= plant.x0[i] <= b.upper


def test_constraint_validation():
    with pytest.raises(ConfigError, match="lower < upper"):
        Constraint("h1", 5.0, 1.0, "hard", unit="cm")
    with pytest.raises(ConfigError, match="'hard' or 'soft'"):
        Constraint("h1", 0.0, 1.0, "firm", unit="cm")
    plant = create_plant("quadruple_tank")
    with pytest.raises(ConfigError, match="no state of that name"):
        plant.with_constraints((Constraint("h9", 0.0, 1.0, "soft"),))
    with pytest.raises(ConfigError, match="in 'm' but the state is in 'cm'"):
        plant.with_constraints((Constraint("h1", 0.0, 1.0, "soft", unit="m"),))
    with pytest.raises(ConfigError, match="outside the plausible box"):
        plant.with_constraints((Constraint("h1", upper=30.0, kind="soft"),))
    with pytest.raises(ConfigError, match="violates"):  # x0 outside a hard constraint
        plant.with_constraints((Constraint("h1", upper=1.0, kind="hard"),))
    with pytest.raises(ConfigError, match="merge them"):
        plant.with_constraints((Constraint("h1", upper=19.0, kind="hard"),
                                Constraint("h1", upper=18.0, kind="hard")))


def test_new_plants_are_listed(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in MODULES:
        assert name in out
    assert "--case nonminphase" in out and "--case swingup" in out


@pytest.mark.parametrize("name", sorted(MODULES))
def test_every_case_builds_and_discretizes(name):
    for case in plant_entry(name).cases:
        for noise in ("gaussian", "uniform"):
            plant = create_plant(name, case, noise)
            model = plant.discretize()
            x1 = model.step(plant.x0, plant.u0)
            assert np.all(np.isfinite(x1))
            # x0 with u0 is a steady state except where the case starts away from one
            # (do-mpc's example starts at its x0 with u0 = 0, history only)
            if (name, case) not in {("cart_pole", "stabilize"), ("van_de_vusse", "dompc")}:
                assert np.all(np.abs(x1 - plant.x0) <= 1e-9 * (1 + np.abs(plant.x0)))
