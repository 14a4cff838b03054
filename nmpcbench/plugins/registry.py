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

Installed entry points are read once per state of ``sys.path`` (its folders and their
modification times): an install by pip, uv or conda adds a metadata folder and so is seen by
the next lookup. An install that only rewrites an existing distribution's metadata in place
(``setup.py develop`` re-run in a source tree) leaves the folders' times alone; call
:func:`rescan` after it.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import OPTIONAL, PROTOCOLS, members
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
    found = dict(_installed(GROUPS[kind], _path_stamp()))
    found.update(_extra[kind])
    return found


def _path_stamp() -> tuple[tuple[str, int | None], ...]:
    """Each folder of ``sys.path`` (absolute) with its modification time (ns; None where it
    does not exist): installing a distribution adds its metadata folder to one of them."""
    out: list[tuple[str, int | None]] = []
    for p in sys.path:
        p = os.path.abspath(p or ".")
        try:
            out.append((p, os.stat(p).st_mtime_ns))
        except OSError:
            out.append((p, None))
    return tuple(out)


@functools.lru_cache(maxsize=16)
def _installed(group: str, stamp: tuple[tuple[str, int | None], ...]) -> dict[str, Any]:
    """The entry points of ``group`` by name, read once per :func:`_path_stamp` (``stamp``):
    reading them scans every installed distribution's metadata (~5 ms), and a study's load
    asks for a plant and a controller per cell (a 256-cell dry run: 512 times). The caller
    copies the dict."""
    return {ep.name: ep for ep in entry_points(group=group)}


def rescan() -> None:
    """Read the installed entry points again at the next lookup (module docstring)."""
    _installed.cache_clear()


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
    if kind in PROTOCOLS:
        check_plugin(kind, name, cls)
    return cls


def _where(kind: str, name: str, cls: Any) -> str:
    return (f"{kind} {name!r} ({getattr(cls, '__module__', '?')}."
            f"{getattr(cls, '__qualname__', repr(cls))})")


def _frozen_dataclass(v: Any) -> bool:
    return (inspect.isclass(v) and dataclasses.is_dataclass(v)
            and v.__dataclass_params__.frozen)  # type: ignore[attr-defined]


def _one_line(v: Any) -> bool:
    return isinstance(v, str) and bool(v.strip()) and "\n" not in v.strip()


#: what each class attribute a protocol declares must be, and the fix when it is not
_CLASS_ATTRIBUTES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "Config": (_frozen_dataclass, "has no nested frozen dataclass Config; declare its "
               "parameters as `@dataclass(frozen=True) class Config: ...` (an empty one if it "
               "has none)"),
    "summary": (_one_line, "has no one-line summary; set the class attribute "
                "`summary = \"...\"` (shown by `nmpcbench list`)"),
    "tune_space": (lambda v: v is None or isinstance(v, Mapping),
                   "declares tune_space as something other than a mapping; give "
                   "`tune_space = {\"param\": (low, high)}`"),
}


def _takes(fn: Any, args: tuple[str, ...]) -> bool:
    """Whether method ``fn`` (of a class, ``self`` first) can be called with ``args``."""
    try:
        inspect.signature(fn).bind(None, *args)
    except TypeError:
        return False
    except ValueError:  # no signature (a builtin): cannot tell
        return True
    return True


def check_plugin(kind: str, name: str, cls: Any) -> None:
    """Check a controller or estimator class against exactly what its protocol declares
    (:data:`nmpcbench.core.interfaces.PROTOCOLS`): every class attribute (``Config`` a frozen
    dataclass, ``summary`` one line), every method, callable with the protocol's arguments;
    of the optional protocols (:data:`~nmpcbench.core.interfaces.OPTIONAL`), the members it
    has. Instance attributes (``needs_true_state``, ``P``), valid after ``build``, are checked
    then (:func:`nmpcbench.core.interfaces.check_built`). A ConfigError names the class and
    what is missing."""
    where = _where(kind, name, cls)
    if not inspect.isclass(cls):
        raise ConfigError(f"{where} is not a class; register the class itself")
    declared = members(PROTOCOLS[kind])
    for attr in declared.class_attributes:
        ok, fix = _CLASS_ATTRIBUTES.get(attr, (lambda v: True, f"has no {attr}"))
        if not hasattr(cls, attr) or not ok(getattr(cls, attr)):
            raise ConfigError(f"{where} {fix}")
    for method, args in declared.methods.items():
        fn = getattr(cls, method, None)
        call = f"{method}({', '.join(args)})"
        if not callable(fn):
            raise ConfigError(f"{where} has no {call} method")
        if not _takes(fn, args):
            raise ConfigError(f"{where}: its {method} cannot be called as {call}, the "
                              f"{kind} protocol's signature (nmpcbench.core.interfaces)")
    for optional in OPTIONAL:
        extra = members(optional)
        for attr in extra.class_attributes:
            ok, fix = _CLASS_ATTRIBUTES[attr]
            if hasattr(cls, attr) and not ok(getattr(cls, attr)):
                raise ConfigError(f"{where} {fix}")
        for method, args in extra.methods.items():
            fn = getattr(cls, method, None)
            if fn is not None and not (callable(fn) and _takes(fn, args)):
                raise ConfigError(f"{where}: its {method} must be a method "
                                  f"{method}({', '.join(args)}) ({optional.__name__})")


def names(kind: str) -> list[str]:
    """Registered names of ``kind`` in ``("plant", "controller", "estimator")``."""
    return sorted(_available(kind))


def check_plant_entry(entry: Any) -> None:
    """Check a plant entry (:class:`PlantEntry`: a name, a callable ``make``, at least one
    case, a one-line summary), or raise one ConfigError naming what is wrong."""
    if not isinstance(entry, PlantEntry):
        raise ConfigError(f"register_plant: {entry!r} is a {type(entry).__name__}, not a "
                          "PlantEntry; give nb.PlantEntry(name=..., make=..., cases={...}, "
                          "summary=...)")
    where = f"plant entry {entry.name!r}"
    problems = []
    if not (isinstance(entry.name, str) and entry.name
            and not any(c.isspace() for c in entry.name)):
        problems.append("name must be a non-empty word (no spaces)")
    if not callable(entry.make):
        problems.append("make must be callable as make(case, noise, **params) -> Plant")
    if not (isinstance(entry.cases, Mapping) and entry.cases and all(
            isinstance(k, str) and k and isinstance(v, str) for k, v in entry.cases.items())):
        problems.append("cases must map at least one case name to a one-line description")
    if not _one_line(entry.summary):
        problems.append("summary must be one line (shown by `nmpcbench list`)")
    if problems:
        raise ConfigError(f"{where}: {'; '.join(problems)}")


def register_plant(entry: PlantEntry) -> None:
    """Make plant ``entry`` available under ``entry.name`` (checked:
    :func:`check_plant_entry`)."""
    check_plant_entry(entry)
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
    constraints (:func:`nmpcbench.core.constraint_overrides.overridden`); all others go to the
    plant's own parameters.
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
    from nmpcbench.core.constraint_overrides import overridden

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
