"""Build frozen parameter dataclasses from plain dicts (TOML, CLI ``--set``), with clear errors.

Plants and controllers declare their parameters as frozen dataclasses; this module turns a
user's mapping into one, checking names and types, so that every config path (Python, TOML,
CLI) fails the same way: naming the key, the expected type and the valid alternatives.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any, TypeVar, cast

from nmpcbench.core.errors import ConfigError

T = TypeVar("T")


def parse_value(text: str) -> Any:
    """A ``--set`` value: a TOML literal (``3``, ``0.1``, ``true``, ``[1, 2]``) or a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignments(items: list[str] | None, where: str = "--set") -> dict[str, Any]:
    """``["a=1", "b.c=x"]`` -> ``{"a": 1, "b.c": "x"}``."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{where} {item!r}: write KEY=VALUE, e.g. {where} kp=2.5")
        out[key.strip()] = parse_value(value.strip())
    return out


def suggest(name: str, options: list[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``options``, or an empty string."""
    close = difflib.get_close_matches(name, options, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""




def _finite(value: float, key: str, where: str) -> float:
    if not math.isfinite(value):
        raise ConfigError(f"{where}{key} = {value!r} must be a finite number; NaN and inf are "
                          "refused wherever parameters enter")
    return value


def _coerce(value: Any, hint: Any, key: str, where: str) -> Any:
    """``value`` converted to ``hint`` or a ConfigError; ``where`` ends with its separator
    (``"controller 'pid': "`` or ``"study.toml: study."``). One converter per kind of type
    (:data:`_BY_ORIGIN`, :data:`_BY_TYPE`); other types pass unchanged."""
    if hint is Any:
        return value
    convert = _BY_ORIGIN.get(typing.get_origin(hint)) or _BY_TYPE.get(hint)
    return value if convert is None else convert(value, hint, key, where)


def _union(value: Any, hint: Any, key: str, where: str) -> Any:
    """The first member of the union that takes ``value`` (None for an optional)."""
    args = typing.get_args(hint)
    if value is None and type(None) in args:
        return None
    errors = []
    for arg in args:
        if arg is type(None):
            continue
        try:
            return _coerce(value, arg, key, where)
        except ConfigError as exc:
            errors.append(str(exc))
    finite = [e for e in errors if "finite" in e]  # the most specific complaint first
    raise ConfigError((finite or errors or [f"{where}{key} has a bad value"])[0])


def _literal(value: Any, hint: Any, key: str, where: str) -> Any:
    args = typing.get_args(hint)
    if value not in args:
        hint_name = suggest(value, [str(a) for a in args]) if isinstance(value, str) else ""
        raise ConfigError(f"{where}{key} = {value!r} must be one of {list(args)}{hint_name}")
    return value


def _tuple(value: Any, hint: Any, key: str, where: str) -> tuple:
    """A tuple (a scalar is a one-entry tuple): ``tuple[X, ...]`` or fixed entries."""
    args = typing.get_args(hint)
    if not isinstance(value, list | tuple):
        value = [value]
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_coerce(v, args[0], key, where) for v in value)
    if len(args) != len(value):
        raise ConfigError(f"{where}{key} needs {len(args)} entries, got {len(value)}")
    return tuple(_coerce(v, a, key, where) for v, a in zip(value, args, strict=True))


def _mapping(value: Any, hint: Any, key: str, where: str) -> dict:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}{key} must be a table/dict, got {value!r}")
    _check_finite_tree(value, key, where)
    return dict(value)


def _float(value: Any, hint: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}{key} = {value!r} must be a number")
    return _finite(float(value), key, where)


def _int(value: Any, hint: Any, key: str, where: str) -> int:
    if isinstance(value, bool) or not (isinstance(value, int) or
                                       (isinstance(value, float) and value.is_integer())):
        raise ConfigError(f"{where}{key} = {value!r} must be an integer")
    return int(value)


def _bool(value: Any, hint: Any, key: str, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where}{key} = {value!r} must be true or false")
    return value


def _str(value: Any, hint: Any, key: str, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where}{key} = {value!r} must be a string")
    return value


_Converter = Callable[[Any, Any, str, str], Any]
#: converters by the origin of a generic hint (``X | Y``, ``Literal[...]``, ``tuple[...]``)
_BY_ORIGIN: dict[Any, _Converter] = {
    typing.Union: _union, types.UnionType: _union, typing.Literal: _literal,
    tuple: _tuple, dict: _mapping, Mapping: _mapping,
}
#: converters by a plain type
_BY_TYPE: dict[Any, _Converter] = {dict: _mapping, float: _float, int: _int, bool: _bool,
                                   str: _str}


def _check_finite_tree(value: Any, key: str, where: str) -> None:
    """No NaN or inf anywhere inside nested tables and lists (e.g. ``estimator_params``)."""
    if isinstance(value, float):
        _finite(value, key, where)
    elif isinstance(value, Mapping):
        for k, v in value.items():
            _check_finite_tree(v, f"{key}.{k}", where)
    elif isinstance(value, list | tuple):
        for v in value:
            _check_finite_tree(v, key, where)


def build(cls: type[T], params: Mapping[str, Any] | None, where: str, *,
          noun: str = "parameter", sep: str = ": ") -> T:
    """Instantiate dataclass ``cls`` from ``params``; unknown keys, bad types, non-finite
    numbers and missing required fields raise a :class:`ConfigError` naming the key.

    Args:
        cls: a dataclass type (fields without a default are required).
        params: user values, e.g. from a TOML table or ``--set``.
        where: the place the values came from, used in messages (``"controller 'pid'"``).
        noun: what a key is called in messages (``"parameter"``, ``"key"``).
        sep: separator between ``where`` and a key (``"."`` gives ``study.toml: study.runs``).
    """
    params = dict(params or {})
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cast(Any, cls))
              if f.init and not f.name.startswith("_")]
    names = [f.name for f in fields]
    unknown = [k for k in params if k not in names]
    if unknown:
        k = unknown[0]
        raise ConfigError(f"{where}{sep}{k}: unknown {noun}{suggest(k, names)}; valid {noun}s "
                          f"are {sorted(names)}")
    for f in fields:
        required = (f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING)
        if required and f.name not in params:
            raise ConfigError(f"{where}{sep}{f.name}: missing; add {f.name} = ...")
    prefix = where + sep
    values = {k: _coerce(v, hints[k], k, prefix) for k, v in params.items()}
    try:
        return cls(**values)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    except ConfigError as exc:  # the dataclass's own range checks: say where the values came
        raise ConfigError(f"{where}{sep}{exc}") from None


def choices(cls: type | None) -> dict[str, tuple[tuple[Any, ...], Any]]:
    """The named options of a parameter dataclass: ``{field: (allowed values, default)}`` for
    every field whose type is a ``Literal`` (also inside ``X | None`` or a union with other
    types, e.g. ``int | Literal["auto"]``: then the literal values are listed). Fields without
    a default get ``dataclasses.MISSING``. Not a dataclass (or None): ``{}``."""
    if cls is None or not dataclasses.is_dataclass(cls):
        return {}
    hints = typing.get_type_hints(cls)
    out: dict[str, tuple[tuple[Any, ...], Any]] = {}
    for f in dataclasses.fields(cls):
        hint = hints.get(f.name)
        parts = typing.get_args(hint) if typing.get_origin(hint) in (
            typing.Union, types.UnionType) else (hint,)
        values = tuple(v for part in parts if typing.get_origin(part) is typing.Literal
                       for v in typing.get_args(part))
        if values:
            out[f.name] = (values, f.default)
    return out


def describe(obj: Any) -> dict[str, Any]:
    """Dataclass -> plain dict (for records)."""
    return dataclasses.asdict(obj)
