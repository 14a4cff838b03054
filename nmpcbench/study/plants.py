"""A variant's plant, built once per process, and the typed description of a recorded run's
plant.

A run record carries its plant's :class:`~nmpcbench.core.plant_info.PlantInfo` (``"plant"``),
so reading a results folder needs no plant plugin. Records written before they carried it are
read through the registry (:func:`record_plant`: the study's ``imports`` and the variant's
plant built as its runs built it).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import Plant
from nmpcbench.core.plant_info import PlantInfo
from nmpcbench.plugins import registry
from nmpcbench.study.frozen import thaw
from nmpcbench.study.runspec import PlantSpec
from nmpcbench.study.spec import Study, Variant


def plant_spec(v: Variant) -> PlantSpec:
    """What builds ``v``'s plant (part of every run's spec)."""
    return PlantSpec.of(v.plant, v.case, v.noise, v.overrides)


@cache
def build_plant(spec: PlantSpec) -> Plant:
    """The plant ``spec`` describes, built once per process (its discretization and
    description are cached on it)."""
    return registry.create_plant(spec.name, spec.case, spec.noise, **thaw(spec.overrides))


def variant_plant(v: Variant) -> Plant:
    """``v``'s nominal plant (built once per process)."""
    return build_plant(plant_spec(v))


def record_plant(study: Study, record: Mapping[str, Any]) -> PlantInfo:
    """The description of a run's plant: the one its record carries, or, for a record written
    before records carried it, that of the variant's plant built from the registry (the
    study's ``imports`` imported first); a ConfigError names the record if neither works."""
    if record.get("plant") is not None:
        return PlantInfo.from_json(record["plant"])
    variant = next((v for v in study.variants if v.label == record["variant"]), None)
    if variant is None:
        raise ConfigError(f"run {record.get('key')}: variant {record['variant']!r} is not in "
                          f"study {study.name!r}")
    registry.import_modules(study.imports, f"run {record.get('key')} (a record without its "
                            "plant description; its plugins are needed)")
    return variant_plant(variant).info
