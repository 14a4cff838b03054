"""A study's changes to a plant's constraints (``overrides = { constraints = {...} }``).

:func:`overridden` reads the study's table signal by signal: each entry is checked on its own
(the signal exists, the table's keys and their values), then changes the plant's matching
constraint or adds one; ``"none"`` removes the signal's constraints. The result is validated
with the plant, as the plant's own constraints are (:func:`nmpcbench.core.constraints.check`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

from nmpcbench.core.constraints import Constraint
from nmpcbench.core.errors import ConfigError

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant


#: the keys of one constraint in a study file's ``constraints`` override
OVERRIDE_KEYS = ("min", "max", "kind", "on", "scale", "weight", "terminal")


def overridden(plant: Plant, spec: Any) -> tuple[Constraint, ...]:
    """``plant``'s constraints with a study file's changes (``overrides = { constraints = {
    T = { max = 140, kind = "soft", weight = 100 } } }``): per signal, a table changes the
    plant's constraint on it (the fields given; ``min``/``max`` the bounds in the signal's
    unit, ``weight`` its own L1 penalty weight, ``terminal = true`` the terminal constraint on
    it) or adds one (``on`` from the signal's name: a state, else an output), and ``"none"``
    removes the signal's constraints. Validated as the plant's own are."""
    if not isinstance(spec, dict):
        raise ConfigError(f"constraints = {spec!r}: give a table of signal -> {{ min, max, kind "
                          "} or 'none'")
    out = list(plant.constraints)
    for signal, change in spec.items():
        _check_override_signal(plant, signal, change)
        if change == "none":
            out = [c for c in out if c.signal != signal]
        else:
            out = _apply_override(plant, out, signal, _override_fields(signal, change))
    return tuple(out)


def _check_override_signal(plant: Plant, signal: str, change: Any) -> None:
    """``signal`` names a state, an output or an expression constraint of ``plant``, and a
    terminal change is not on an input."""
    states = [s.name for s in plant.states]
    outputs = [s.name for s in plant.outputs]
    inputs = [s.name for s in plant.inputs]
    signals = (*states, *outputs)
    if (signal in inputs and isinstance(change, dict) and change.get("terminal") is True
            and signal not in signals):
        raise ConfigError(f"constraints.{signal}: a terminal constraint on the input "
                          f"{signal!r}; terminal constraints are on the final state (a "
                          "state or an output); bound inputs with u_min/u_max")
    named = [c.signal for c in plant.constraints if c.on == "expression"]
    if signal not in signals and signal not in named:
        raise ConfigError(f"constraints.{signal}: plant {plant.name} has no state or output "
                          f"{signal!r}; its states are {states}, its outputs {outputs}"
                          + (f", its expression constraints {named}" if named else ""))


def _override_fields(signal: str, change: Any) -> dict[str, Any]:
    """The :class:`Constraint` fields a study's table for ``signal`` sets (``min``/``max``
    as ``lower``/``upper``), checked key by key."""
    if not isinstance(change, dict) or not change:
        raise ConfigError(f"constraints.{signal} = {change!r}: give a table with some of "
                          f"{list(OVERRIDE_KEYS)}, or 'none'")
    unknown = sorted(set(change) - set(OVERRIDE_KEYS))
    if unknown:
        raise ConfigError(f"constraints.{signal}: unknown keys {unknown}; use "
                          f"{list(OVERRIDE_KEYS)}")
    fields: dict[str, Any] = {k: change[k] for k in ("kind", "on") if k in change}
    if "terminal" in change:
        fields["terminal"] = _override_terminal(signal, change["terminal"])
    if "weight" in change:
        fields["weight"] = _override_weight(signal, change["weight"])
    for key, name in (("min", "lower"), ("max", "upper"), ("scale", "scale")):
        if key in change:
            fields[name] = _override_number(signal, key, change[key])
    return fields


def _override_terminal(signal: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"constraints.{signal}.terminal = {value!r}: write true or false")
    return value


def _override_weight(signal: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ConfigError(f"constraints.{signal}.weight = {value!r}: give a positive "
                          "number (the L1 penalty per scale and step)")
    return float(value)


def _override_number(signal: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"constraints.{signal}.{key} = {value!r}: give a number in "
                          "the signal's unit")
    return float(value)


def _apply_override(plant: Plant, out: list[Constraint], signal: str,
                    fields: dict[str, Any]) -> list[Constraint]:
    """``out`` with the first constraint on ``signal`` of the same terminality (and the
    table's kind, if it names one) changed by ``fields``, or with a new one added."""
    kind = fields.get("kind")
    terminal = fields.get("terminal", False)
    mine = [i for i, c in enumerate(out) if c.signal == signal
            and c.terminal == terminal and (kind is None or c.kind == kind)]
    if not mine:
        return [*out, _added(plant, signal, fields)]
    out = list(out)
    out[mine[0]] = _changed(out[mine[0]], fields)
    return out


def _changed(base: Constraint, fields: dict[str, Any]) -> Constraint:
    """``base`` with ``fields`` set; new bounds without a scale get the default scale."""
    if ("lower" in fields or "upper" in fields) and "scale" not in fields:
        fields = {**fields, "scale": None}  # resolved anew for the new bounds
    return replace(base, **fields, reason=f"{base.reason} (changed by the study)".strip())


def _added(plant: Plant, signal: str, fields: dict[str, Any]) -> Constraint:
    """A new constraint on ``signal`` (``on`` from its name: a state, else an output), in
    the signal's unit."""
    fields = dict(fields)
    states = [s.name for s in plant.states]
    on = fields.pop("on", "state" if signal in states else "output")
    signals = plant.states if on == "state" else plant.outputs
    names = [s.name for s in signals]
    if signal not in names:
        raise ConfigError(f"constraints.{signal}: no constraint on it to change and no {on} "
                          f"of that name to add one on; its states are {states}, its outputs "
                          f"{[s.name for s in plant.outputs]}")
    return Constraint(signal, on=on, unit=signals[names.index(signal)].unit,
                      reason="set by the study", **fields)
