"""Names -> plants, controllers and estimators.

The framework knows none of them by name: they plug in through the entry-point groups
``nmpcbench.plants``, ``nmpcbench.controllers`` and ``nmpcbench.estimators`` (declared in the
distribution's ``pyproject.toml``), or at run time with :func:`register_plant`,
:func:`register_controller` and :func:`register_estimator`.

A plant entry point names a :class:`PlantEntry`; a controller or estimator entry point names a
class with a nested frozen dataclass ``Config`` (its parameters), a one-line ``summary`` and the
methods of its protocol (:mod:`nmpcbench.core.interfaces`): ``build(problem)``, ``reset(rng)``
and ``step(k, y)`` for a controller, ``update(k, y, u_prev)`` instead of ``step`` for an
estimator. Registration and loading an entry point check this (:func:`check_plugin`) and refuse
a class that does not follow it, naming what is missing.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import Plant
from nmpcbench.core.noise import KINDS
from nmpcbench.plugins import params as _params


@dataclass(frozen=True)
class PlantEntry:
    """How to build a plant.

    Attributes:
        name: registry name.
        make: ``make(case, noise, **params) -> Plant``; ``params`` are the plant's physical and
            noise parameters (its own dataclass), validated by the plant module.
        cases: case name -> one-line description; the first is the default.
        summary: one line for ``nmpcbench list``.
    """

    name: str
    make: Callable[..., Plant]
    cases: Mapping[str, str]
    summary: str

    @property
    def default_case(self) -> str:
        return next(iter(self.cases))


#: kind -> entry-point group
GROUPS = {"plant": "nmpcbench.plants", "controller": "nmpcbench.controllers",
          "estimator": "nmpcbench.estimators"}
_extra: dict[str, dict[str, Any]] = {"plant": {}, "controller": {}, "estimator": {}}


def _available(kind: str) -> dict[str, Any]:
    found = {ep.name: ep for ep in entry_points(group=GROUPS[kind])}
    found.update(_extra[kind])
    return found


class UnknownNameError(ConfigError):
    """A plant, controller or estimator name that nothing registered (in this process)."""


def _load(kind: str, name: str) -> Any:
    found = _available(kind)
    if name not in found:
        raise UnknownNameError(
            f"unknown {kind} {name!r}{_params.suggest(name, list(found))}; available: "
            f"{sorted(found)} (see `nmpcbench list`; is the package installed with pip?)"
        )
    obj = found[name]
    if not hasattr(obj, "load"):
        return obj  # registered at run time: checked then
    cls = obj.load()
    if kind in _METHODS:
        check_plugin(kind, name, cls)
    return cls


#: the methods each plugin kind must have, with the arguments they take after ``self``
_METHODS = {
    "controller": (("build", "problem"), ("reset", "rng"), ("step", "k, y")),
    "estimator": (("build", "problem"), ("reset", "rng"), ("update", "k, y, u_prev")),
}


def check_plugin(kind: str, name: str, cls: Any) -> None:
    """Check a controller or estimator class against its protocol, or raise a ConfigError
    naming the class and what is missing (see the module docstring)."""
    where = (f"{kind} {name!r} ({getattr(cls, '__module__', '?')}."
             f"{getattr(cls, '__qualname__', repr(cls))})")
    if not inspect.isclass(cls):
        raise ConfigError(f"{where} is not a class; register the class itself")
    config = getattr(cls, "Config", None)
    if not (inspect.isclass(config) and dataclasses.is_dataclass(config)
            and config.__dataclass_params__.frozen):  # type: ignore[attr-defined]
        raise ConfigError(f"{where} has no nested frozen dataclass Config; declare its "
                          "parameters as `@dataclass(frozen=True) class Config: ...` (an empty "
                          "one if it has none)")
    summary = getattr(cls, "summary", None)
    if not (isinstance(summary, str) and summary.strip() and "\n" not in summary.strip()):
        raise ConfigError(f"{where} has no one-line summary; set the class attribute "
                          "`summary = \"...\"` (shown by `nmpcbench list`)")
    for method, args in _METHODS[kind]:
        if not callable(getattr(cls, method, None)):
            raise ConfigError(f"{where} has no {method}({args}) method{_hint(cls, method)}")
    old = _positional_count(getattr(cls, "reset", None))
    if old is not None and old >= 3:
        raise ConfigError(f"{where} has the old reset(model, problem, rng); split it into "
                          "build(problem) (construction, once per plant variant) and reset(rng) "
                          "(one episode)")


def _hint(cls: Any, method: str) -> str:
    if method == "build" and _positional_count(getattr(cls, "reset", None)) == 3:
        return ("; split its reset(model, problem, rng) into build(problem) and reset(rng) "
                "(problem.model is the model)")
    return ""


def _positional_count(fn: Any) -> int | None:
    """Positional parameters of a method, ``self`` excluded (None if unknown)."""
    if not callable(fn):
        return None
    try:
        params = list(inspect.signature(fn).parameters.values())
    except (TypeError, ValueError):
        return None
    pos = [p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return max(len(pos) - 1, 0)


def names(kind: str) -> list[str]:
    """Registered names of ``kind`` in ``("plant", "controller", "estimator")``."""
    return sorted(_available(kind))


def register_plant(entry: PlantEntry) -> None:
    _extra["plant"][entry.name] = entry


def register_controller(name: str, cls: type) -> None:
    """Make controller class ``cls`` available as ``name`` (checked: :func:`check_plugin`)."""
    check_plugin("controller", name, cls)
    _extra["controller"][name] = cls


def register_estimator(name: str, cls: type) -> None:
    """Make estimator class ``cls`` available as ``name`` (checked: :func:`check_plugin`)."""
    check_plugin("estimator", name, cls)
    _extra["estimator"][name] = cls


def plant_entry(name: str) -> PlantEntry:
    return _load("plant", name)


def controller_class(name: str) -> type:
    return _load("controller", name)


def estimator_class(name: str) -> type:
    return _load("estimator", name)


def create_plant(
    name: str, case: str | None = None, noise: str = "gaussian", **overrides: Any
) -> Plant:
    """Build plant ``name`` (case, noise kind) and apply overrides.

    Overrides whose key is a scenario field of :class:`Plant` (``Plant.OVERRIDABLE``: dt,
    duration, x0, ...) replace that field; ``constraints`` changes the plant's state and output
    constraints (:func:`nmpcbench.core.constraints.overridden`); all others go to the plant's
    own parameters.
    """
    entry = plant_entry(name)
    case = entry.default_case if case is None else str(case)
    if case not in entry.cases:
        raise ConfigError(
            f"plant {name!r} has no case {case!r}; its cases are {list(entry.cases)}"
        )
    if noise not in KINDS:
        raise ConfigError(f"noise {noise!r} is unknown; use one of {list(KINDS)}")
    changes = overrides.pop("constraints", None)  # the plant's constraints, changed
    scenario = {k: v for k, v in overrides.items() if k in Plant.OVERRIDABLE}
    physical = {k: v for k, v in overrides.items() if k not in Plant.OVERRIDABLE}
    plant = entry.make(case=case, noise=noise, **physical)
    if changes is None:
        return plant.with_overrides(**scenario)
    from nmpcbench.core.constraints import overridden

    # the new constraints and the scenario fields together: validated against each other
    return plant.with_overrides(overridden(plant, changes), **scenario)


def create_controller(name: str, params: Mapping[str, Any] | None = None, *,
                      where: str | None = None) -> Any:
    """Instantiate controller ``name`` from a parameter mapping (validated by its ``Config``).

    ``where`` names the source of the parameters in error messages (default
    ``controller 'name'``), e.g. the study file and the controller's label.
    """
    cls: Any = controller_class(name)  # a plugin class with a nested Config
    return cls(_params.build(cls.Config, params, where or f"controller {name!r}"))


def create_estimator(name: str, params: Mapping[str, Any] | None = None, *,
                     where: str | None = None) -> Any:
    """Instantiate estimator ``name`` from a parameter mapping (validated by its ``Config``)."""
    cls: Any = estimator_class(name)
    return cls(_params.build(cls.Config, params, where or f"estimator {name!r}"))


def import_modules(modules: Sequence[str], where: str) -> None:
    """Import ``modules`` (each may register plugins); a failure names ``where`` and the fix."""
    import importlib

    for mod in modules:
        try:
            importlib.import_module(mod)
        except ImportError as exc:
            raise ConfigError(f"{where}: cannot import {mod!r} ({exc}); install the module or "
                              "put it on PYTHONPATH") from None
