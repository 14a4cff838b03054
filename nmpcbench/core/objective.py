"""A controller's own cost: a stage cost and a terminal cost over a plant's signals.

    J = sum_{i=0..N-1} l(x(k+i+1), u(k+i), du(k+i), r(k+i+1), p) + m(x(k+N), r(k+N), p)

with ``du(k+i) = u(k+i) - u(k+i-1)`` (``u(k-1)`` the input applied last), ``r`` the reference
of the controlled states and ``p`` the plant's parameters: the same pairing of the predicted
state with the input that led to it as the tracking cost (eq. 5) and as the stage constraint
rows (:mod:`nmpcbench.core.constraints`). Each of ``l`` and ``m`` is either

- text over the plant's symbols (:mod:`nmpcbench.core.expressions`: states, inputs, outputs,
  ``du_<input>``, ``r_<state>``, parameters), e.g. ``stage = "-cB * F_V"``, parsed safely, or
- a Python callable building a CasADi expression: ``stage(x, u, du, r, p)`` and
  ``terminal(x, r, p)``, with SX column vectors and ``p`` the dict of scalar parameters.

A plant module names objectives (``Plant.objectives = {"economic": Objective(...)}``) and a
study selects one per controller (``objective = "economic"``) or writes its own (``objective =
{ stage = "...", terminal = "..." }``), see :func:`resolve`. ``None``/``"tracking"`` keeps the
controller's standard tracking cost.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.expressions import input_names, names_in, parse, plant_symbols

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant

#: the name of the standard tracking cost (no :class:`Objective`)
TRACKING = "tracking"

Term = str | Callable[..., Any] | None


@dataclass(frozen=True)
class Objective:
    """Stage cost ``stage`` and terminal cost ``terminal`` (module docstring); either may be
    None (zero). ``name``: how records call it; ``description``: one line, with units."""

    stage: Term = None
    terminal: Term = None
    name: str = "custom"
    description: str = ""

    def __post_init__(self) -> None:
        for key in ("stage", "terminal"):
            v = getattr(self, key)
            if v is not None and not isinstance(v, str) and not callable(v):
                raise ConfigError(f"objective {self.name!r}: {key} = {v!r}: give an expression "
                                  "as text or a callable building a CasADi expression")
        if self.stage is None and self.terminal is None:
            raise ConfigError(f"objective {self.name!r}: give a stage cost, a terminal cost or "
                              "both")

    def stage_cost(self, plant: Plant, x: Any, u: Any, du: Any, r: Any,
                   controlled: tuple[int, ...]) -> Any:
        """``l(x, u, du, r, p)`` as a CasADi expression (0 without a stage cost)."""
        if self.stage is None:
            return 0
        if isinstance(self.stage, str):
            symbols = plant_symbols(plant, x, u, du, r, controlled)
            return _scalar(parse(self.stage, symbols, self._where("stage")), self, "stage")
        return _scalar(self.stage(x, u, du, r, _params(plant)), self, "stage")

    def terminal_cost(self, plant: Plant, x: Any, r: Any, controlled: tuple[int, ...]) -> Any:
        """``m(x, r, p)`` as a CasADi expression (0 without a terminal cost)."""
        if self.terminal is None:
            return 0
        if isinstance(self.terminal, str):
            where = self._where("terminal")
            used = sorted(names_in(self.terminal, where) & input_names(plant))
            if used:
                raise ConfigError(f"{where}: the terminal cost is on the final state only, but "
                                  f"{self.terminal!r} uses the input(s) {used}")
            symbols = plant_symbols(plant, x, None, None, r, controlled)
            return _scalar(parse(self.terminal, symbols, where), self, "terminal")
        return _scalar(self.terminal(x, r, _params(plant)), self, "terminal")

    def describe(self) -> dict[str, Any]:
        """JSON-friendly form for records (a callable by its qualified name)."""
        def text(v: Term) -> str | None:
            return v if v is None or isinstance(v, str) else getattr(v, "__qualname__", repr(v))
        return {"name": self.name, "stage": text(self.stage), "terminal": text(self.terminal),
                "description": self.description}

    def _where(self, part: str) -> str:
        return f"objective {self.name!r}, {part} cost"


def _params(plant: Plant) -> dict[str, float]:
    return {k: float(v) for k, v in plant.params.items()
            if isinstance(v, int | float | np.number) and not isinstance(v, bool)}


def _scalar(expr: Any, obj: Objective, part: str) -> Any:
    if hasattr(expr, "numel") and expr.numel() != 1:
        raise ConfigError(f"objective {obj.name!r}: the {part} cost has {expr.numel()} entries; "
                          "a cost is a scalar")
    return expr


def objective_entries(spec: Any, used: Objective | None) -> dict[str, Any]:
    """The ``describe()`` entries of a controller's objective: ``objective`` (the option as
    given, an :class:`Objective` as its description) where one was given, ``objective_used``
    (what :func:`resolve` made of it) where the controller is built with one."""
    out: dict[str, Any] = {}
    if spec is not None:
        out["objective"] = spec.describe() if isinstance(spec, Objective) else spec
    if used is not None:
        out["objective_used"] = used.describe()
    return out


def resolve(plant: Plant, spec: Any, where: str) -> Objective | None:
    """The objective a controller's ``objective`` option names for ``plant``: None for the
    standard tracking cost (``None`` or ``"tracking"``), one of the plant's named objectives
    (a string), an :class:`Objective`, or a table ``{ stage = "...", terminal = "..." }`` of
    expressions (checked against the plant's symbols here, so a bad one fails at load)."""
    if spec is None or spec == TRACKING:
        return None
    if isinstance(spec, Objective):
        obj = spec
    elif isinstance(spec, str):
        named = getattr(plant, "objectives", {}) or {}
        if spec not in named:
            raise ConfigError(f"{where}: objective = {spec!r}: plant {plant.name} names the "
                              f"objectives {[*sorted(named), TRACKING]}; or give "
                              "{ stage = \"...\", terminal = \"...\" }")
        obj = named[spec]
    elif isinstance(spec, Mapping):
        unknown = sorted(set(spec) - {"stage", "terminal", "description"})
        if unknown:
            raise ConfigError(f"{where}: objective has unknown keys {unknown}; use stage, "
                              "terminal (expressions as text)")
        for key in ("stage", "terminal"):
            if key in spec and not isinstance(spec[key], str):
                raise ConfigError(f"{where}: objective.{key} = {spec[key]!r}: write the "
                                  "expression as a string")
        obj = Objective(spec.get("stage"), spec.get("terminal"), "custom",
                        str(spec.get("description", "")))
    else:
        raise ConfigError(f"{where}: objective = {spec!r}: give a name ({TRACKING!r} or one of "
                          "the plant's) or { stage = \"...\", terminal = \"...\" }")
    check(plant, obj, where)
    return obj


def check(plant: Plant, obj: Objective, where: str) -> None:
    """Build both costs once on symbols: an unknown symbol or a bad construct is a
    ConfigError naming ``where``."""
    import casadi as ca

    x, u, du = ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.nu), ca.SX.sym("du", plant.nu)
    idx = tuple(plant.reference.indices)
    r = ca.SX.sym("r", len(idx))
    try:
        obj.stage_cost(plant, x, u, du, r, idx)
        obj.terminal_cost(plant, x, r, idx)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
