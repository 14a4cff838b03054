"""State and output constraints of a plant, and the violation a run makes of them.

A plant declares its constraints beside the plausible box (``Plant.constraints``), each a
:class:`Constraint` ``lower <= z <= upper`` on one state, one noise-free output or one
expression ``g(x, u)`` (``on = "expression"``, text over the plant's signal names parsed by
:mod:`nmpcbench.core.expressions`, e.g. ``"F_V * (T - 100)"``), in that signal's unit. A
*path* constraint holds at every sample; a *terminal* one (``terminal = True``) only at the
end (NMPC: on the plan's last state x_N; a run: at its last sample t_K); a terminal
constraint depends on the state only (never on an input):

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
h(x(t_k)), k = 0..K (the initial state included, as in the criteria); an expression's input is
the one that led to x(t_k), u(k-1) (u(-1) = u0, the history before the run): the same pairing
``(x_{i+1}, u_i)`` as NMPC's stage rows. A terminal constraint's v is 0 but at k = K. Per run
(``violation_metrics``), per constraint and summed:

- ``steps``: samples with v > 0 (summed: samples where any constraint is violated);
- ``max``: the largest v, in the unit (summed: the largest v / scale over the constraints);
- ``integral``: sum_k v_k (convention ``sum``) or dt sum_k v_k (``integral``, rectangle rule),
  like the criteria (summed: the sum over constraints of integral / scale).

``scale`` is what a violation is measured against where constraints of different units meet (the
totals, and the controllers' penalty weights): by default, on a state, half the width of the
state's plausible box (the unit in which NMPC scales its states); on an output or an
expression, the width of
``[lower, upper]`` when both bounds are finite, else the magnitude of the finite bound (1 if it
is 0). A plant may set it; the plant resolves the default (``Plant.constraints`` hold it).

The metric keys are ``viol_steps``, ``viol_max``, ``viol_integral`` and, per constraint,
``viol_<key>_steps`` etc. with ``key = f"{signal}_{kind}"`` (``f"{signal}_terminal_{kind}"``
for a terminal one; one constraint per key).

``weight``: the penalty weight of this constraint in a controller's exact L1 penalty (per
scale and step; None: the controller's own ``constraint_weight``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import casadi as ca
import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.expressions import input_names, names_in, parse, plant_symbols

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant

KINDS = ("hard", "soft")
ON = ("state", "output", "expression")


def _is_positive(value: Any) -> bool:
    """Whether ``value`` is a finite number > 0 (an int or a float, not a bool)."""
    return (not isinstance(value, bool) and isinstance(value, int | float)
            and math.isfinite(value) and value > 0)


def _check_choices(who: str, kind: Any, on: Any) -> None:
    """``kind`` is one of KINDS and ``on`` one of ON."""
    if kind not in KINDS:
        raise ConfigError(f"{who}: kind {kind!r} must be 'hard' or 'soft'")
    if on not in ON:
        raise ConfigError(f"{who}: on = {on!r} must be 'state' or 'output'")


def _bounds(who: str, lower: Any, upper: Any) -> tuple[float, float]:
    """``(lower, upper)`` as floats with ``lower < upper``, infinite only on a free side and
    finite on at least one."""
    lo, hi = float(lower), float(upper)
    free_ok = not (math.isinf(lo) and lo > 0) and not (math.isinf(hi) and hi < 0)
    if math.isnan(lo) or math.isnan(hi) or not lo < hi or not free_ok:
        raise ConfigError(f"{who}: need lower < upper (infinite on a free side), got "
                          f"[{lower}, {upper}]")
    if math.isinf(lo) and math.isinf(hi):
        raise ConfigError(f"{who}: both bounds are infinite; give at least one")
    return lo, hi


def _check_scale(who: str, scale: Any) -> None:
    """``scale`` is None (the default) or a positive number."""
    if scale is not None and not (math.isfinite(scale) and scale > 0):
        raise ConfigError(f"{who}: scale = {scale} must be a positive number")


def _check_weight(who: str, weight: Any) -> None:
    """``weight`` is None (the controller's) or a positive number."""
    if weight is not None and not _is_positive(weight):
        raise ConfigError(f"{who}: weight = {weight!r} must be a positive number (the "
                          "L1 penalty per scale and step)")


def _check_expr(who: str, on: str, expr: str) -> None:
    """An expression constraint has ``expr``, and no other constraint has one."""
    if (on == "expression") != bool(expr):
        raise ConfigError(f"{who}: an expression constraint needs expr (text), and only "
                          "it: use on = 'expression' with expr = \"...\"")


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
        expr: ``g(x, u)`` as text over the plant's signal names (``on = "expression"`` only);
            ``signal`` is then the constraint's name.
        terminal: only at the end (the plan's x_N; a run's last sample), module docstring.
        weight: this constraint's L1 penalty weight per scale and step (None: the
            controller's ``constraint_weight``); > 0.
    """

    signal: str
    lower: float = -math.inf
    upper: float = math.inf
    kind: Literal["hard", "soft"] = "soft"
    on: Literal["state", "output"] = "state"
    unit: str = ""
    reason: str = ""
    scale: float | None = None
    expr: str = ""
    terminal: bool = False
    weight: float | None = None

    def __post_init__(self) -> None:
        who = f"constraint on {self.signal!r}"
        _check_choices(who, self.kind, self.on)
        lo, hi = _bounds(who, self.lower, self.upper)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        _check_scale(who, self.scale)
        _check_weight(who, self.weight)
        _check_expr(who, self.on, self.expr)
        if not isinstance(self.terminal, bool):
            raise ConfigError(f"{who}: terminal = {self.terminal!r} must be true or false")

    @property
    def key(self) -> str:
        """``signal_kind`` (``signal_terminal_kind``): the constraint's name in metric keys
        (unique per plant)."""
        return f"{self.signal}_terminal_{self.kind}" if self.terminal else \
            f"{self.signal}_{self.kind}"

    @property
    def label(self) -> str:
        """A short human-readable form, e.g. ``"|p| <= 2.4 m (hard)"``."""
        unit = f" {self.unit}" if self.unit else ""
        lo, hi = self.lower, self.upper
        z = f"{self.signal} = {self.expr}" if self.expr else self.signal
        if math.isfinite(lo) and math.isfinite(hi):
            body = (f"|{z}| ≤ {hi:.4g}" if lo == -hi else f"{lo:.4g} ≤ {z} ≤ {hi:.4g}")
        elif math.isfinite(hi):
            body = f"{z} ≤ {hi:.4g}"
        else:
            body = f"{z} ≥ {lo:.4g}"
        at_end = ", terminal" if self.terminal else ""
        return f"{body}{unit} ({self.kind}{at_end})"

    def describe(self) -> dict[str, Any]:
        """JSON-friendly form for records (infinite bounds as None)."""
        d = asdict(self)
        for name in ("expr", "terminal", "weight"):  # new fields: only where set
            if d[name] in ("", False, None):
                del d[name]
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
    """Every constraint of ``plant`` names one of its signals with the same unit (an expression
    parses over its signal names, a terminal one names no input), no two share a key, a state
    constraint's finite bounds lie in the plausible box, and the initial state satisfies every
    hard path constraint (a ConfigError otherwise)."""
    keys: list[str] = []
    for c in plant.constraints:
        if c.on == "expression":
            _check_expression(plant, c)
        else:
            _check_signal(plant, c)
        if c.key in keys:
            raise ConfigError(f"plant {plant.name}: two {c.kind} constraints with key {c.key!r}; "
                              "merge them into one interval")
        keys.append(c.key)
    hard = [i for i, c in enumerate(plant.constraints) if c.kind == "hard" and not c.terminal]
    if hard:
        x0, u0 = np.asarray(plant.x0)[None, :], np.asarray(plant.u0)[None, :]
        v = violation(plant, x0, U=u0)[0]
        bad = [plant.constraints[i].label for i in hard if v[i] > 0]
        if bad:
            raise ConfigError(f"plant {plant.name}: the initial state x0 = "
                              f"{np.asarray(plant.x0).tolist()} violates {bad}; every run would "
                              "fail at t = 0: move x0 or the bound")


def _check_signal(plant: Plant, c: Constraint) -> None:
    """A constraint on a state or an output names one, in its unit, inside the box."""
    signals = plant.states if c.on == "state" else plant.outputs
    names = [sig.name for sig in signals]
    if c.signal not in names:
        if c.terminal and c.signal in [sig.name for sig in plant.inputs]:
            raise ConfigError(f"plant {plant.name}: terminal constraint on the input "
                              f"{c.signal!r}: a terminal constraint is on the final state; "
                              "bound inputs with u_min/u_max")
        raise ConfigError(f"plant {plant.name}: constraint on {c.signal!r}: no {c.on} of "
                          f"that name; its {c.on}s are {names}")
    sig = signals[names.index(c.signal)]
    if c.unit and c.unit != sig.unit:
        raise ConfigError(f"plant {plant.name}: constraint on {c.signal!r} is in {c.unit!r} "
                          f"but the {c.on} is in {sig.unit!r}; give bounds in {sig.unit}")
    if c.on == "state":
        i = names.index(c.signal)
        lo, hi = plant.x_min[i], plant.x_max[i]
        for b in (c.lower, c.upper):
            if math.isfinite(b) and not lo <= b <= hi:
                raise ConfigError(
                    f"plant {plant.name}: {c.label} has a bound outside the plausible box "
                    f"[{lo:g}, {hi:g}] of {c.signal}: a run would diverge before the "
                    "violation is measured; widen x_min/x_max or move the bound")


def _check_expression(plant: Plant, c: Constraint) -> None:
    """An expression constraint parses over the plant's symbols; a terminal one uses no
    input."""
    where = f"plant {plant.name}: constraint {c.signal!r}"
    if c.terminal:
        used = sorted(names_in(c.expr, where) & input_names(plant))
        if used:
            raise ConfigError(f"{where}: a terminal constraint is on the final state only, "
                              f"but {c.expr!r} uses the input(s) {used}")
    _expression(plant, c, ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.nu))


def _expression(plant: Plant, c: Constraint, x: Any, u: Any) -> Any:
    """``g(x, u)`` of the expression constraint ``c`` (``u`` None: a terminal one)."""
    symbols = plant_symbols(plant, x, None if c.terminal else u)
    return parse(c.expr, symbols, f"plant {plant.name}: constraint {c.signal!r}")


def bounds(constraints: Sequence[Constraint]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(lower, upper, scale)`` of the constraints as arrays (infinite where free)."""
    return (np.array([c.lower for c in constraints], float),
            np.array([c.upper for c in constraints], float),
            np.array([c.scale for c in constraints], float))


def signal_expression(plant: Plant, x: Any, constraints: Sequence[Constraint] | None = None,
                      h: ca.Function | None = None, u: Any = None) -> Any:
    """The constrained signals at the (symbolic or numeric) state ``x`` and input ``u`` (the
    one that led to ``x``; needed by expressions of an input): a column with one entry per
    constraint (a state entry, an entry of ``h(x)`` or the expression); ``h`` defaults to the
    plant's (an expression's outputs are always the plant's ``h``)."""
    constraints = plant.constraints if constraints is None else constraints
    h = plant.h if h is None else h
    states = [s.name for s in plant.states]
    outputs = [s.name for s in plant.outputs]
    y: Any = h(x) if any(c.on == "output" for c in constraints) else None
    rows = []
    for c in constraints:
        if c.on == "state":
            rows.append(x[states.index(c.signal)])
        elif c.on == "output":
            rows.append(y[outputs.index(c.signal)])
        else:
            if u is None and not c.terminal:
                raise ConfigError(f"constraint {c.signal!r}: {c.expr!r} needs the input")
            rows.append(_expression(plant, c, x, u))
    return ca.vertcat(*rows) if rows else ca.DM.zeros(0, 1)


def signal_function(plant: Plant, constraints: Sequence[Constraint] | None = None,
                    h: ca.Function | None = None) -> ca.Function:
    """``(x, u) -> z`` (one entry per constraint), see :func:`signal_expression`."""
    x, u = ca.SX.sym("x", plant.n), ca.SX.sym("u", plant.nu)
    return ca.Function("constrained_signals", [x, u],
                       [signal_expression(plant, x, constraints, h, u)], ["x", "u"], ["z"])


def inputs_before(u: np.ndarray, u0: np.ndarray, samples: int) -> np.ndarray:
    """``(samples, s)``: at sample k the input that led to x(t_k), u(k-1), with u(-1) = ``u0``
    (and the last input held past the end of ``u``)."""
    u = np.asarray(u, float).reshape(-1, np.size(u0))
    out = np.empty((samples, np.size(u0)))
    out[0] = u0
    n = min(samples - 1, u.shape[0])
    out[1:n + 1] = u[:n]
    out[n + 1:] = out[n]
    return out


def at_end_only(v: np.ndarray, constraints: Sequence[Constraint] | Sequence[dict]) -> None:
    """Zero (in place) the violations ``v`` (K+1, n_c) of terminal constraints before the
    last sample."""
    for j, c in enumerate(constraints):
        if c.get("terminal", False) if isinstance(c, dict) else getattr(c, "terminal", False):
            v[:-1, j] = 0.0


def violation(plant: Plant, X: np.ndarray, constraints: Sequence[Constraint] | None = None,
              h: ca.Function | None = None, U: np.ndarray | None = None) -> np.ndarray:
    """``v`` (K, n_constraints) of the states ``X`` (K, n) (module docstring); NaN where a
    state is not finite. ``h`` evaluates output constraints (default: the plant's); ``U``
    (K, s): the input that led to each state (:func:`inputs_before`; default: ``u0``
    throughout)."""
    constraints = plant.constraints if constraints is None else constraints
    X = np.atleast_2d(np.asarray(X, float))
    if not constraints:
        return np.zeros((X.shape[0], 0))
    U = np.broadcast_to(plant.u0, (X.shape[0], plant.nu)) if U is None else np.atleast_2d(U)
    fn = signal_function(plant, constraints, h)
    Z = np.asarray(fn.map(X.shape[0])(X.T, U.T)).T.reshape(X.shape[0], -1)
    v = excess(Z, *bounds(constraints)[:2])
    at_end_only(v, constraints)
    return v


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
