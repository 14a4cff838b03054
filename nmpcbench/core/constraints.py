"""State and output constraints of a plant, and the violation a run makes of them.

A plant declares its constraints beside the plausible box (``Plant.constraints``), each a
:class:`Constraint` ``lower <= z <= upper`` on one state or one noise-free output ``z``, in that
signal's unit:

- ``hard``: the plant's safety or integrity (a tank overflows, the cart hits the end of its
  track); a run that violates one at any sample is a failure (outcome ``constraint``,
  :mod:`nmpcbench.core.outcome`), though it is simulated to its end and its criteria count.
- ``soft``: what a controller should respect (an operating window, a margin from a hard
  limit); a violation is measured, not a failure.

The plausible box (``Plant.x_min``/``x_max``) is a different thing: the region where the model
means something; leaving it ends a run as diverged. A state constraint's finite bounds must lie
inside the box, so that its violation is measured before a run ends (checked by the plant).

Violation of constraint c at sample k (``violation``): ``v_ck = max(0, lower_c - z_ck, z_ck -
upper_c)`` in the signal's unit, on the true state x(t_k) and the true noise-free output
h(x(t_k)), k = 0..K (the initial state included, as in the criteria). Per run
(``violation_metrics``), per constraint and summed:

- ``steps``: samples with v > 0 (summed: samples where any constraint is violated);
- ``max``: the largest v, in the unit (summed: the largest v / scale over the constraints);
- ``integral``: sum_k v_k (convention ``sum``) or dt sum_k v_k (``integral``, rectangle rule),
  like the criteria (summed: the sum over constraints of integral / scale).

``scale`` is what a violation is measured against where constraints of different units meet (the
totals, and the controllers' penalty weights): by default, on a state, half the width of the
state's plausible box (the unit in which NMPC scales its states); on an output, the width of
``[lower, upper]`` when both bounds are finite, else the magnitude of the finite bound (1 if it
is 0). A plant may set it; the plant resolves the default (``Plant.constraints`` hold it).

The metric keys are ``viol_steps``, ``viol_max``, ``viol_integral`` and, per constraint,
``viol_<key>_steps`` etc. with ``key = f"{signal}_{kind}"`` (one constraint per signal and kind).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import casadi as ca
import numpy as np

from nmpcbench.core.errors import ConfigError

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant

KINDS = ("hard", "soft")
ON = ("state", "output")


@dataclass(frozen=True)
class Constraint:
    """``lower <= z <= upper`` on the state or output named ``signal``, in its unit.

    Attributes:
        signal: the name of a state (``on = "state"``) or an output (``on = "output"``).
        lower, upper: the bounds (``-inf``/``inf``: none on that side), in the signal's unit.
        kind: ``"hard"`` (safety: a violation is a failure) or ``"soft"`` (for the controller).
        on: ``"state"`` or ``"output"`` (the noise-free ``h(x)``).
        unit: the signal's unit; checked against the plant's signal when given.
        reason: one line: where the bound comes from.
        scale: the size violations are measured against in totals and penalties, in the unit
            (None: the default of the module docstring, resolved by the plant).
    """

    signal: str
    lower: float = -math.inf
    upper: float = math.inf
    kind: Literal["hard", "soft"] = "soft"
    on: Literal["state", "output"] = "state"
    unit: str = ""
    reason: str = ""
    scale: float | None = None

    def __post_init__(self) -> None:
        who = f"constraint on {self.signal!r}"
        if self.kind not in KINDS:
            raise ConfigError(f"{who}: kind {self.kind!r} must be 'hard' or 'soft'")
        if self.on not in ON:
            raise ConfigError(f"{who}: on = {self.on!r} must be 'state' or 'output'")
        lo, hi = float(self.lower), float(self.upper)
        if math.isnan(lo) or math.isnan(hi) or not lo < hi or (math.isinf(lo) and lo > 0) or (
                math.isinf(hi) and hi < 0):
            raise ConfigError(f"{who}: need lower < upper (infinite on a free side), got "
                              f"[{self.lower}, {self.upper}]")
        if math.isinf(lo) and math.isinf(hi):
            raise ConfigError(f"{who}: both bounds are infinite; give at least one")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        if self.scale is not None and not (math.isfinite(self.scale) and self.scale > 0):
            raise ConfigError(f"{who}: scale = {self.scale} must be a positive number")

    @property
    def key(self) -> str:
        """``signal_kind``: the constraint's name in metric keys (unique per plant)."""
        return f"{self.signal}_{self.kind}"

    @property
    def label(self) -> str:
        """A short human-readable form, e.g. ``"|p| <= 2.4 m (hard)"``."""
        unit = f" {self.unit}" if self.unit else ""
        lo, hi = self.lower, self.upper
        if math.isfinite(lo) and math.isfinite(hi):
            body = (f"|{self.signal}| ≤ {hi:.4g}" if lo == -hi else
                    f"{lo:.4g} ≤ {self.signal} ≤ {hi:.4g}")
        elif math.isfinite(hi):
            body = f"{self.signal} ≤ {hi:.4g}"
        else:
            body = f"{self.signal} ≥ {lo:.4g}"
        return f"{body}{unit} ({self.kind})"

    def describe(self) -> dict[str, Any]:
        """JSON-friendly form for records (infinite bounds as None)."""
        d = asdict(self)
        d.update(lower=self.lower if math.isfinite(self.lower) else None,
                 upper=self.upper if math.isfinite(self.upper) else None,
                 key=self.key, label=self.label)
        return d


def resolved(plant: Plant) -> tuple[Constraint, ...]:
    """``plant.constraints`` with every default ``scale`` filled in (module docstring)."""
    out = []
    for c in plant.constraints:
        if not isinstance(c, Constraint):
            raise ConfigError(f"plant {plant.name}: constraints must be "
                              f"nmpcbench.core.constraints.Constraint objects, got {c!r}")
        if c.scale is None:
            states = [s.name for s in plant.states]
            if c.on == "state" and c.signal in states:
                i = states.index(c.signal)
                scale = float(plant.x_max[i] - plant.x_min[i]) / 2
            elif math.isfinite(c.upper - c.lower):
                scale = c.upper - c.lower
            else:
                scale = abs(c.lower if math.isfinite(c.lower) else c.upper)
            c = replace(c, scale=scale if scale > 0 else 1.0)
        out.append(c)
    return tuple(out)


def check(plant: Plant) -> None:
    """Every constraint of ``plant`` names one of its signals with the same unit, no two share a
    signal and kind, a state constraint's finite bounds lie in the plausible box, and the
    initial state satisfies every hard constraint (a ConfigError otherwise)."""
    keys: list[str] = []
    for c in plant.constraints:
        signals = plant.states if c.on == "state" else plant.outputs
        names = [sig.name for sig in signals]
        if c.signal not in names:
            raise ConfigError(f"plant {plant.name}: constraint on {c.signal!r}: no {c.on} of "
                              f"that name; its {c.on}s are {names}")
        sig = signals[names.index(c.signal)]
        if c.unit and c.unit != sig.unit:
            raise ConfigError(f"plant {plant.name}: constraint on {c.signal!r} is in {c.unit!r} "
                              f"but the {c.on} is in {sig.unit!r}; give bounds in {sig.unit}")
        if c.key in keys:
            raise ConfigError(f"plant {plant.name}: two {c.kind} constraints on {c.signal!r}; "
                              "merge them into one interval")
        keys.append(c.key)
        if c.on == "state":
            i = names.index(c.signal)
            lo, hi = plant.x_min[i], plant.x_max[i]
            for b in (c.lower, c.upper):
                if math.isfinite(b) and not lo <= b <= hi:
                    raise ConfigError(
                        f"plant {plant.name}: {c.label} has a bound outside the plausible box "
                        f"[{lo:g}, {hi:g}] of {c.signal}: a run would diverge before the "
                        "violation is measured; widen x_min/x_max or move the bound")
    hard = [i for i, c in enumerate(plant.constraints) if c.kind == "hard"]
    if hard:
        v = violation(plant, np.asarray(plant.x0)[None, :])[0]
        bad = [plant.constraints[i].label for i in hard if v[i] > 0]
        if bad:
            raise ConfigError(f"plant {plant.name}: the initial state x0 = "
                              f"{np.asarray(plant.x0).tolist()} violates {bad}; every run would "
                              "fail at t = 0: move x0 or the bound")


def bounds(constraints: Sequence[Constraint]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(lower, upper, scale)`` of the constraints as arrays (infinite where free)."""
    return (np.array([c.lower for c in constraints], float),
            np.array([c.upper for c in constraints], float),
            np.array([c.scale for c in constraints], float))


def signal_expression(plant: Plant, x: Any, constraints: Sequence[Constraint] | None = None,
                      h: ca.Function | None = None) -> Any:
    """The constrained signals at the (symbolic or numeric) state ``x``: a column with one
    entry per constraint (a state entry or an entry of ``h(x)``); ``h`` defaults to the
    plant's."""
    constraints = plant.constraints if constraints is None else constraints
    h = plant.h if h is None else h
    states = [s.name for s in plant.states]
    outputs = [s.name for s in plant.outputs]
    y: Any = h(x) if any(c.on == "output" for c in constraints) else None
    rows = [x[states.index(c.signal)] if c.on == "state" else y[outputs.index(c.signal)]
            for c in constraints]
    return ca.vertcat(*rows) if rows else ca.DM.zeros(0, 1)


def signal_function(plant: Plant, constraints: Sequence[Constraint] | None = None,
                    h: ca.Function | None = None) -> ca.Function:
    """``x -> z`` (one entry per constraint), see :func:`signal_expression`."""
    x = ca.SX.sym("x", plant.n)
    return ca.Function("constrained_signals", [x],
                       [signal_expression(plant, x, constraints, h)], ["x"], ["z"])


def violation(plant: Plant, X: np.ndarray, constraints: Sequence[Constraint] | None = None,
              h: ca.Function | None = None) -> np.ndarray:
    """``v`` (K, n_constraints) of the states ``X`` (K, n) (module docstring); NaN where a
    state is not finite. ``h`` evaluates output constraints (default: the plant's)."""
    constraints = plant.constraints if constraints is None else constraints
    X = np.atleast_2d(np.asarray(X, float))
    if not constraints:
        return np.zeros((X.shape[0], 0))
    fn = signal_function(plant, constraints, h)
    Z = np.asarray(fn.map(X.shape[0])(X.T)).T.reshape(X.shape[0], -1)
    return excess(Z, *bounds(constraints)[:2])


def excess(Z: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """``max(0, lower - Z, Z - upper)`` per entry of the signals ``Z`` (K, n_c); NaN where
    ``Z`` is not finite."""
    with np.errstate(invalid="ignore"):
        v = np.fmax(np.maximum(lower - Z, Z - upper), 0.0)
    v[~np.isfinite(Z)] = np.nan
    return v


def violation_metrics(v: np.ndarray, constraints: Sequence[dict[str, Any]], dt: float,
                      convention: str = "sum") -> dict[str, float]:
    """Steps, maximum and integral of the violations ``v`` (K+1, n_c), per constraint and
    summed (module docstring). ``constraints``: the records' ``describe()`` dicts (key, scale),
    in the columns' order. Empty without constraints."""
    if not constraints:
        return {}
    v = np.asarray(v, float).reshape(-1, len(constraints))
    factor = 1.0 if convention == "sum" else float(dt)
    scale = np.array([c["scale"] for c in constraints], float)
    out: dict[str, float] = {}
    if not np.all(np.isfinite(v)):
        nan = math.nan
        out.update(viol_steps=nan, viol_max=nan, viol_integral=nan)
        for c in constraints:
            out.update({f"viol_{c['key']}_{q}": nan for q in ("steps", "max", "integral")})
        return out
    integral = v.sum(axis=0) * factor
    peak = v.max(axis=0) if v.shape[0] else np.zeros(len(constraints))
    out["viol_steps"] = float(np.sum(np.any(v > 0, axis=1)))
    out["viol_max"] = float(np.max(peak / scale))
    out["viol_integral"] = float(np.sum(integral / scale))
    for j, c in enumerate(constraints):
        out[f"viol_{c['key']}_steps"] = float(np.sum(v[:, j] > 0))
        out[f"viol_{c['key']}_max"] = float(peak[j])
        out[f"viol_{c['key']}_integral"] = float(integral[j])
    return out


def hard_violated(v: np.ndarray, constraints: Sequence[Constraint] | Sequence[dict]) -> bool:
    """Whether any hard constraint is violated at any (finite) sample of ``v`` (K+1, n_c)."""
    kinds = [c["kind"] if isinstance(c, dict) else c.kind for c in constraints]
    hard = [j for j, kind in enumerate(kinds) if kind == "hard"]
    if not hard:
        return False
    vh = np.asarray(v, float)[:, hard]
    return bool(np.any(np.nan_to_num(vh, nan=0.0) > 0))


#: the keys of one constraint in a study file's ``constraints`` override
OVERRIDE_KEYS = ("min", "max", "kind", "on", "scale")


def overridden(plant: Plant, spec: Any) -> tuple[Constraint, ...]:
    """``plant``'s constraints with a study file's changes (``overrides = { constraints = {
    T = { max = 140, kind = "soft" } } }``): per signal, a table changes the plant's constraint
    on it (the fields given; ``min``/``max`` the bounds in the signal's unit) or adds one
    (``on`` from the signal's name: a state, else an output), and ``"none"`` removes the
    signal's constraints. Validated as the plant's own are."""
    if not isinstance(spec, dict):
        raise ConfigError(f"constraints = {spec!r}: give a table of signal -> {{ min, max, kind "
                          "}} or 'none'")
    states = [s.name for s in plant.states]
    outputs = [s.name for s in plant.outputs]
    out = list(plant.constraints)
    for signal, change in spec.items():
        if signal not in states and signal not in outputs:
            raise ConfigError(f"constraints.{signal}: plant {plant.name} has no state or output "
                              f"{signal!r}; its states are {states}, its outputs {outputs}")
        if change == "none":
            out = [c for c in out if c.signal != signal]
            continue
        if not isinstance(change, dict) or not change:
            raise ConfigError(f"constraints.{signal} = {change!r}: give a table with some of "
                              f"{list(OVERRIDE_KEYS)}, or 'none'")
        unknown = sorted(set(change) - set(OVERRIDE_KEYS))
        if unknown:
            raise ConfigError(f"constraints.{signal}: unknown keys {unknown}; use "
                              f"{list(OVERRIDE_KEYS)}")
        fields: dict[str, Any] = {k: change[k] for k in ("kind", "on") if k in change}
        for key, field in (("min", "lower"), ("max", "upper"), ("scale", "scale")):
            if key in change:
                v = change[key]
                if isinstance(v, bool) or not isinstance(v, int | float):
                    raise ConfigError(f"constraints.{signal}.{key} = {v!r}: give a number in "
                                      "the signal's unit")
                fields[field] = float(v)
        kind = fields.get("kind")
        mine = [i for i, c in enumerate(out) if c.signal == signal
                and (kind is None or c.kind == kind)]
        if mine:
            i = mine[0]
            base = out[i]
            if ("lower" in fields or "upper" in fields) and "scale" not in fields:
                fields["scale"] = None  # resolved anew for the new bounds
            out[i] = replace(base, **fields, reason=f"{base.reason} (changed by the study)"
                             .strip())
        else:
            on = fields.pop("on", "state" if signal in states else "output")
            unit = (plant.states[states.index(signal)].unit if on == "state"
                    else plant.outputs[outputs.index(signal)].unit)
            out.append(Constraint(signal, on=on, unit=unit, reason="set by the study",
                                  **fields))
    return tuple(out)
