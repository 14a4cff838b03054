"""Frozen, hashable copies of JSON-like values (tables of a study file, controller parameters).

:func:`freeze` turns dicts into :class:`FrozenMap` (keys sorted) and lists into tuples, so a
run's description can be hashed and compared; :func:`thaw` gives the plain JSON form back
(dicts and lists), as ``json.loads(json.dumps(value, sort_keys=True))`` would.

Two frozen values are equal only if their JSON forms are: ``1``, ``1.0`` and ``True`` compare
equal in Python but are different parameters, so equality and the hash compare the type of
every scalar too.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any


def _tag(value: Any) -> Any:
    """A hashable key that tells apart what JSON tells apart (``1`` from ``1.0`` and ``True``)."""
    if isinstance(value, FrozenMap):
        return ("map", value._key)
    if isinstance(value, tuple):
        return ("seq", tuple(_tag(v) for v in value))
    return (type(value), value)


class FrozenMap(Mapping[str, Any]):
    """An immutable, hashable mapping with sorted keys and frozen values (:func:`freeze`)."""

    __slots__ = ("_dict", "_hash", "_items", "_key")
    _dict: dict[str, Any]
    _hash: int
    _items: tuple[tuple[str, Any], ...]
    _key: tuple[Any, ...]

    def __init__(self, items: Mapping[str, Any] | None = None) -> None:
        pairs = tuple(sorted((k, freeze(v)) for k, v in dict(items or {}).items()))
        object.__setattr__(self, "_items", pairs)
        object.__setattr__(self, "_dict", dict(pairs))
        object.__setattr__(self, "_key", tuple((k, _tag(v)) for k, v in pairs))
        object.__setattr__(self, "_hash", hash(self._key))

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("FrozenMap is immutable")

    def __getitem__(self, key: str) -> Any:
        return self._dict[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._dict)

    def __len__(self) -> int:
        return len(self._items)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, FrozenMap) and self._key == other._key

    def __hash__(self) -> int:
        return self._hash

    def __repr__(self) -> str:
        return f"FrozenMap({thaw(self)!r})"

    def __reduce__(self) -> tuple[type[FrozenMap], tuple[dict[str, Any]]]:
        return FrozenMap, (dict(self._items),)


def freeze(value: Any) -> Any:
    """``value`` with every mapping a :class:`FrozenMap` and every list or tuple a tuple."""
    if isinstance(value, FrozenMap):
        return value
    if isinstance(value, Mapping):
        return FrozenMap(value)
    if isinstance(value, list | tuple):
        return tuple(freeze(v) for v in value)
    return value


def thaw(value: Any) -> Any:
    """The plain JSON form of a frozen ``value``: dicts (sorted keys) and lists."""
    if isinstance(value, FrozenMap):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [thaw(v) for v in value]
    return value
