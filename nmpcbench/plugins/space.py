"""Search spaces of controller parameters: what a study's ``tune`` key and a controller's
declared ``tune_space`` mean, checked against the controller's ``Config``.

A space maps parameter names to ranges, written the same way in a study file and in a
controller's class attribute ``tune_space`` (:data:`DeclaredSpace`)::

    kp = [0.5, 50]            # a float field: log scale when low > 0, else linear
    horizon = [5, 30]         # an int field: integers low..high (inclusive), linear
    solver = ["sqp", "rti"]   # strings: one of the choices

Each range becomes a :class:`Dimension`, which maps the unit interval onto its values
(:meth:`Dimension.decode`), so every optimizer searches the same unit cube.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import declared_space_of
from nmpcbench.plugins.params import suggest

#: a controller's declared search space: name -> (low, high) or a tuple of string choices
DeclaredSpace = Mapping[str, tuple[float, float] | tuple[int, int] | tuple[str, ...]]


@dataclass(frozen=True)
class Dimension:
    """One searched parameter.

    Attributes:
        name: the Config field.
        kind: ``"float"`` (in [low, high]), ``"int"`` (low..high inclusive) or ``"choice"``.
        low, high: the range in the parameter's own unit (0 for choices).
        log: whether a float range is searched on a log scale (low > 0).
        choices: the strings of a ``"choice"`` dimension.
    """

    name: str
    kind: Literal["float", "int", "choice"]
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    choices: tuple[str, ...] = ()

    def decode(self, z: float) -> float | int | str:
        """The value at ``z`` in [0, 1] of the unit interval."""
        z = min(max(float(z), 0.0), 1.0)
        if self.kind == "choice":
            return self.choices[min(int(z * len(self.choices)), len(self.choices) - 1)]
        if self.kind == "int":
            n = int(self.high - self.low) + 1
            return int(self.low) + min(int(z * n), n - 1)
        if self.log:
            return float(math.exp(math.log(self.low) + z * (math.log(self.high) -
                                                            math.log(self.low))))
        return float(self.low + z * (self.high - self.low))

    def describe(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @staticmethod
    def from_json(d: Mapping[str, Any]) -> Dimension:
        return Dimension(**{**d, "choices": tuple(d.get("choices", ()))})


def _field_kind(hint: Any) -> str | None:
    """``"float"``, ``"int"`` or ``"str"`` for a Config field's type (None: not searchable)."""
    parts = (typing.get_args(hint) if typing.get_origin(hint) in (typing.Union,
                                                                  types.UnionType)
             else (hint,))
    if float in parts:
        return "float"
    if int in parts:
        return "int"
    if str in parts or any(typing.get_origin(p) is Literal for p in parts):
        return "str"
    return None


def searchable(config: type) -> dict[str, str]:
    """The Config fields a space may name: field -> ``"float"``, ``"int"`` or ``"str"``."""
    hints = typing.get_type_hints(config)
    out = {}
    for f in dataclasses.fields(config):
        kind = _field_kind(hints[f.name])
        if kind is not None and not f.name.startswith("_"):
            out[f.name] = kind
    return out


def _dimension(name: str, kind: str, raw: Any, where: str) -> Dimension:
    at = f"{where}.{name}"
    if not isinstance(raw, Sequence) or isinstance(raw, str) or len(raw) == 0:
        raise ConfigError(f"{at} = {raw!r}: write a range [low, high] or a list of choices")
    if all(isinstance(v, str) for v in raw):
        if kind != "str":
            raise ConfigError(f"{at} = {list(raw)!r}: {name} is a {kind} field; give a range "
                              "[low, high]")
        return Dimension(name, "choice", choices=tuple(dict.fromkeys(raw)))
    if len(raw) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                and math.isfinite(v) for v in raw):
        raise ConfigError(f"{at} = {list(raw)!r}: write a range [low, high] of two finite "
                          "numbers, or a list of strings for choices")
    low, high = float(raw[0]), float(raw[1])
    if kind == "str":
        raise ConfigError(f"{at} = {list(raw)!r}: {name} takes strings; list the choices")
    if not low < high:
        raise ConfigError(f"{at} = {list(raw)!r}: an empty range; give low < high")
    if kind == "int":
        if not (low.is_integer() and high.is_integer()):
            raise ConfigError(f"{at} = {list(raw)!r}: {name} is an integer; give integer "
                              "bounds")
        return Dimension(name, "int", low, high)
    return Dimension(name, "float", low, high, log=low > 0)


def parse_space(config: type, raw: Mapping[str, Any], where: str) -> tuple[Dimension, ...]:
    """``raw`` (name -> range) checked against the Config dataclass ``config``: unknown or
    unsearchable names, empty ranges and wrong kinds raise a :class:`ConfigError` naming
    ``where`` and the key."""
    fields = searchable(config)
    if not raw:
        raise ConfigError(f"{where}: an empty search space; name at least one parameter")
    dims = []
    for name, rng in raw.items():
        if name not in fields:
            raise ConfigError(f"{where}.{name}: not a tunable parameter"
                              f"{suggest(name, sorted(fields))}; valid ones are "
                              f"{sorted(fields)}")
        dims.append(_dimension(name, fields[name], rng, where))
    return tuple(dims)


def declared_space(cls: type, where: str) -> tuple[Dimension, ...]:
    """The space a controller class declares (``tune_space``), checked like a study's."""
    space = declared_space_of(cls)
    if not space:
        raise ConfigError(f"{where}: the controller declares no search space (tune_space); "
                          "give the ranges, e.g. tune = { kp = [0.5, 50] }")
    return parse_space(cls.Config, {k: list(v) for k, v in space.items()},  # type: ignore[attr-defined]
                       f"{where} (declared tune_space)")


def decode(dims: Sequence[Dimension], z: Sequence[float]) -> dict[str, Any]:
    """Parameters at the point ``z`` of the unit cube."""
    return {d.name: d.decode(v) for d, v in zip(dims, z, strict=True)}
