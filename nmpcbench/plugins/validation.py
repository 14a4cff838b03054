"""Range checks for the ``Config`` dataclasses of the controllers and estimators.

Each ``Config.__post_init__`` calls these, so a bad value fails where it enters (Python, a
study file, ``--set``) with one message that names the controller, the key, the value, what it
must be and how to fix it::

    nmpc: horizon = 0 must be an integer >= 1; give the prediction horizon in steps

Values may be scalars or tuples (per-component weights); ``None`` means "take the default" and
is never checked here. Non-finite numbers are refused everywhere. What needs the plant (a
horizon cap, plant-dependent defaults) is checked when the controller is built.

Choices are not restated: a field annotated ``Literal[...]`` (or ``Literal[...] | None``) says
what it accepts, and :func:`check_choices` (one call per ``__post_init__``) checks every such
field from the annotations, for a ``Config`` made in Python where no parser checked it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

from nmpcbench.core.errors import ConfigError


def _numbers(value: Any) -> list[float] | None:
    """The numbers in ``value`` (a scalar or a sequence), or None if it is not numeric."""
    items = value if isinstance(value, list | tuple) else [value]
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, int | float):
            return None
        out.append(float(v))
    return out


def _fail(who: str, key: str, value: Any, requirement: str, fix: str) -> ConfigError:
    shown = list(value) if isinstance(value, tuple) else value
    return ConfigError(f"{who}: {key} = {shown!r} must be {requirement}; {fix}")


def check(who: str, key: str, value: Any, requirement: str, fix: str, ok) -> None:
    """Raise a :class:`ConfigError` unless ``ok(x)`` holds for every finite number x of
    ``value`` (``None`` passes)."""
    if value is None:
        return
    nums = _numbers(value)
    if nums is None or not nums or not all(math.isfinite(x) and ok(x) for x in nums):
        raise _fail(who, key, value, requirement, fix)


def finite(who: str, key: str, value: Any, fix: str) -> None:
    """Finite numbers (any sign)."""
    check(who, key, value, "a finite number (or a list of them)", fix, lambda x: True)


def nonnegative(who: str, key: str, value: Any, fix: str) -> None:
    """Finite and >= 0 (weights, scales, spreads)."""
    check(who, key, value, "finite and >= 0", fix, lambda x: x >= 0)


def positive(who: str, key: str, value: Any, fix: str) -> None:
    """Finite and > 0 (temperatures, tolerances)."""
    check(who, key, value, "finite and > 0", fix, lambda x: x > 0)


def integer(who: str, key: str, value: Any, fix: str, minimum: int = 1) -> None:
    """An integer >= ``minimum`` (horizons, samples, particles, iterations)."""
    check(who, key, value, f"an integer >= {minimum}", fix,
          lambda x: x == int(x) and x >= minimum)


def in_range(who: str, key: str, value: Any, fix: str, lo: float, hi: float,
             lo_open: bool = False, hi_open: bool = False) -> None:
    """A finite number in the interval from ``lo`` to ``hi`` (open ends as given)."""
    text = f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    check(who, key, value, text, fix,
          lambda x: (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi))


def one_of(who: str, key: str, value: Any, options: tuple | list, fix: str = "") -> None:
    """One of ``options`` (for Literal fields set from Python, where no parser checked them)."""
    if value not in options:
        raise ConfigError(f"{who}: {key} = {value!r} must be one of {list(options)}"
                          + (f"; {fix}" if fix else ""))


@functools.cache
def _choice_fields(cls: type) -> tuple[tuple[str, tuple[Any, ...], bool], ...]:
    """(field, allowed values, whether None passes) of every field of dataclass ``cls``
    annotated ``Literal[...]`` or ``Literal[...] | None``."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint = hints.get(f.name)
        parts = (typing.get_args(hint) if typing.get_origin(hint) in (typing.Union,
                 types.UnionType) else (hint,))
        literal = [p for p in parts if typing.get_origin(p) is typing.Literal]
        if literal and all(p is type(None) or p in literal for p in parts):
            out.append((f.name, tuple(v for p in literal for v in typing.get_args(p)),
                        type(None) in parts))
    return tuple(out)


def check_choices(config: Any, who: str, fixes: Mapping[str, str] | None = None) -> None:
    """Raise a :class:`ConfigError` (as :func:`one_of`) for the first field of the dataclass
    instance ``config`` whose value is not among its ``Literal`` annotation's; ``fixes``: a
    hint per field, appended to its message."""
    cls: type = type(config)
    for name, options, optional in _choice_fields(cls):
        value = getattr(config, name)
        if not (optional and value is None):
            one_of(who, name, value, options, (fixes or {}).get(name, ""))
