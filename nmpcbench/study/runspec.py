"""What one run depends on, typed: :class:`RunSpec` and its parts, and its canonical digest.

A run is fixed by its plant (:class:`PlantSpec`), its controller (registry name and
parameters), the prediction model, its variant's scenario (:class:`ScenarioSpec`: model
mismatch and disturbances), the seed and the success test. Every part is frozen and hashable
(tables as :class:`~nmpcbench.study.frozen.FrozenMap`), so workers cache built plants and
closed loops on the parts themselves.

:func:`digest` is the record's ``spec_hash``: the first 16 hex digits of the SHA-256 of the
run's canonical JSON. That JSON is the one the runs were keyed by when the spec was made of
JSON strings (each part JSON-encoded with sorted keys, inside a JSON object with sorted
keys; the run index left out; an empty scenario or default model left out), so the digests
of records written before the spec was typed are unchanged: resume, ``tuned.toml`` and the
committed baselines keep matching (``tests/test_runspec.py`` pins a few).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from nmpcbench.study.frozen import FrozenMap, freeze, thaw
from nmpcbench.study.spec import slug


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


@dataclass(frozen=True)
class PlantSpec:
    """What builds a variant's plant: registry ``name``, ``case``, ``noise`` and the
    ``overrides`` passed to its factory."""

    name: str
    case: str | None
    noise: str
    overrides: FrozenMap = field(default_factory=FrozenMap)

    @staticmethod
    def of(name: str, case: str | None, noise: str, overrides: Any = None) -> PlantSpec:
        return PlantSpec(name, case, noise, FrozenMap(overrides or {}))

    def to_json(self) -> dict[str, Any]:
        """``{"name", "case", "noise", "overrides"}`` (the form digests are taken of)."""
        return {"name": self.name, "case": self.case, "noise": self.noise,
                "overrides": thaw(self.overrides)}


@dataclass(frozen=True)
class ScenarioSpec:
    """A variant's model mismatch (parameter -> its law's table) and disturbances (one table
    each), as validated (:func:`nmpcbench.study.config.read_study`); parsed by
    :mod:`nmpcbench.study.scenario`."""

    mismatch: FrozenMap = field(default_factory=FrozenMap)
    disturbances: tuple[FrozenMap, ...] = ()

    @staticmethod
    def of(mismatch: Any = None, disturbances: Any = ()) -> ScenarioSpec:
        return ScenarioSpec(FrozenMap(mismatch or {}), tuple(FrozenMap(d) for d in disturbances))

    @property
    def empty(self) -> bool:
        """Neither mismatch nor disturbances: the nominal plant as it is."""
        return not self.mismatch and not self.disturbances

    def __bool__(self) -> bool:
        return not self.empty

    def to_json(self) -> dict[str, Any]:
        return {"mismatch": thaw(self.mismatch), "disturbances": thaw(self.disturbances)}


@dataclass(frozen=True)
class RunSpec:
    """Everything one run depends on.

    ``params`` are the controller's parameters and ``model`` its prediction model's choice
    (empty: the plant's default), both as :class:`FrozenMap`; ``band`` and ``tail`` the
    success test (None: the plant's band); ``imports`` the modules every worker imports."""

    variant: str
    controller: str
    seed: int
    index: int
    plant: PlantSpec
    controller_name: str
    params: FrozenMap
    band: tuple[float, ...] | None
    tail: float
    convention: str
    imports: tuple[str, ...] = ()
    scenario: ScenarioSpec = field(default_factory=ScenarioSpec)
    model: FrozenMap = field(default_factory=FrozenMap)

    @property
    def key(self) -> str:
        """Record path below ``runs/``: ``variant/controller/seed_000007``."""
        return f"{slug(self.variant)}/{slug(self.controller)}/seed_{self.seed:06d}"

    @property
    def hash(self) -> str:
        """:func:`digest` (a changed study re-runs the cell)."""
        return digest(self)

    def controller_params(self) -> dict[str, Any]:
        """The controller's parameters as plain JSON values (what its Config receives)."""
        return thaw(self.params)

    def model_choice(self) -> dict[str, Any]:
        """The prediction model's choice as plain JSON values (empty: the default)."""
        return thaw(self.model)


def canonical_json(spec: RunSpec) -> str:
    """The JSON :func:`digest` hashes (module docstring)."""
    d: dict[str, Any] = {
        "variant": spec.variant, "controller": spec.controller, "seed": spec.seed,
        "plant": _canonical(spec.plant.to_json()), "controller_name": spec.controller_name,
        "params": _canonical(thaw(spec.params)), "band": spec.band, "tail": spec.tail,
        "convention": spec.convention, "imports": spec.imports,
    }
    if not spec.scenario.empty:  # runs without them keep the digests they had
        d["scenario"] = _canonical(spec.scenario.to_json())
    if spec.model:
        d["model"] = _canonical(thaw(spec.model))
    return json.dumps(d, sort_keys=True)


def digest(spec: RunSpec) -> str:
    """The run's ``spec_hash``: 16 hex digits of the SHA-256 of :func:`canonical_json`."""
    return hashlib.sha256(canonical_json(spec).encode()).hexdigest()[:16]


__all__ = ["FrozenMap", "PlantSpec", "RunSpec", "ScenarioSpec", "canonical_json", "digest",
           "freeze", "thaw"]
