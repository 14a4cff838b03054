"""A run's scenario beyond the nominal plant: its variant's model mismatch and disturbances.

A :class:`~nmpcbench.study.runner.RunSpec` carries them as tables (``scenario``, a
:class:`~nmpcbench.study.runspec.ScenarioSpec`, empty without them); here they are parsed once
per process, the true parameters of a run are drawn from its
seed (:mod:`nmpcbench.core.mismatch`) and the true plant is built by the plant's module with
them. The built loop of the cell stays the nominal one (its controller sees the nominal plant):
:meth:`nmpcbench.core.simulate.ClosedLoop.run` takes the true plant and the disturbances.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache
from typing import TYPE_CHECKING

from nmpcbench.core.disturbance import Disturbance
from nmpcbench.core.mismatch import ParameterLaw
from nmpcbench.core.mismatch import draw as draw_parameters
from nmpcbench.core.model import Plant
from nmpcbench.plugins import registry
from nmpcbench.study.frozen import thaw
from nmpcbench.study.runspec import PlantSpec, ScenarioSpec

if TYPE_CHECKING:
    from nmpcbench.study.runspec import RunSpec


@dataclass(frozen=True)
class Scenario:
    """A variant's model mismatch (parameter -> law) and disturbances, parsed."""

    mismatch: dict[str, ParameterLaw]
    disturbances: tuple[Disturbance, ...]


@cache
def _parse(scenario: ScenarioSpec) -> Scenario:
    laws = {k: ParameterLaw(**{key: tuple(v) if isinstance(v, list) else v  # type: ignore[arg-type]
                               for key, v in law.items()})
            for k, law in thaw(scenario.mismatch).items()}
    # the tables' keys are sorted (FrozenMap); draws do not depend on it (one stream each)
    return Scenario(laws, tuple(Disturbance(**d) for d in thaw(scenario.disturbances)))


@lru_cache(maxsize=8)
def _true_plant(plant: PlantSpec, drawn: tuple[tuple[str, float], ...]) -> Plant:
    """The true plant with the drawn parameters (kept while they repeat: fixed offsets)."""
    return registry.create_plant(plant.name, plant.case, plant.noise,
                                 **{**thaw(plant.overrides), **dict(drawn)})


def true_plant_of(spec: RunSpec, nominal: Plant) -> tuple[Plant | None, dict[str, float]]:
    """The run's true plant (None: the ``nominal`` one, the variant's) and the drawn
    parameter values."""
    laws = scenario_of(spec).mismatch
    if not laws:
        return None, {}
    drawn = draw_parameters(laws, nominal.params, spec.seed)
    return _true_plant(spec.plant, tuple(sorted(drawn.items()))), drawn


def scenario_of(spec: RunSpec) -> Scenario:
    """The parsed mismatch and disturbances of ``spec``'s variant."""
    return _parse(spec.scenario)
