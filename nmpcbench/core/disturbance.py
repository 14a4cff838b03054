"""Disturbances on the true plant: steps, ramps, pulses and unmeasured noise, on an input or a
state, that the controller does not see.

A :class:`Disturbance` acts on one channel:

- ``on = "input"``: ``d_u`` adds to the input the true plant receives, ``f(x, u + d_u)``, in the
  input's unit (not clipped: a load or an actuator offset is not bounded by the actuator's
  range; the recorded ``u`` stays the controller's clipped input);
- ``on = "state"``: ``d_x`` adds to the true drift, ``dx/dt = f(x, u + d_u) + d_x``, in the
  state's unit per time unit (a heat load, a leak, a force per mass).

Both are held over each sampling interval at their value at t_k = k dt (zero-order hold), and
enter the drift *inside* the integrator (:func:`disturbed_step`): every Euler or RK4 substep
of the true plant sees them, so a constant state disturbance is integrated as exactly as the
drift itself (a linear plant gives the closed forms of the tests). Shapes in time, ``t`` in the
plant's time unit:

- ``step``: ``value`` for ``t >= time``;
- ``pulse``: ``value`` for ``time <= t < end``;
- ``ramp``: ``slope (t - time)`` for ``time <= t < end``, then held at ``slope (end - time)``
  (``end`` optional: a ramp that never stops);
- ``noise``: an unmeasured random disturbance, ``std`` times a unit-variance sample of ``law``
  (``"gaussian"`` or ``"uniform"``) per sampling interval, for ``time <= t < end``;
  ``correlation`` b in [0, 1) makes it AR(1), ``e_k = b e_(k-1) + sqrt(1 - b^2) z_k`` (the same
  std, correlated over about 1/(1 - b) steps).

Disturbances on the same channel add up. Randomness: disturbance j of a run draws from
``SeedSequence(seed, spawn_key=(3, j))``, a stream of the run seed alone (the plant noise uses
``(0, i)``, the controller ``(1,)``, model mismatch ``(2, .)``): every controller of a cell
faces the same disturbance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Literal

import casadi as ca
import numpy as np

from nmpcbench.core.errors import ConfigError

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant

KINDS = ("step", "ramp", "pulse", "noise")
#: the keys each kind takes beyond kind, on, index, time (required ones first)
_KEYS = {"step": (("value",), ()), "pulse": (("value", "end"), ()),
         "ramp": (("slope",), ("end",)), "noise": (("std",), ("end", "law", "correlation"))}
_OPTIONAL = ("value", "slope", "end", "std", "law", "correlation")
STREAM = 3


@dataclass(frozen=True)
class Disturbance:
    """One disturbance (module docstring for the meaning of every key).

    Attributes:
        kind: ``"step"``, ``"ramp"``, ``"pulse"`` or ``"noise"``.
        on: ``"input"`` or ``"state"``.
        index: which input or state (0-based).
        time: when it starts, in the plant's time unit.
        value: level of a step or pulse (input unit, or state unit per time unit).
        slope: rate of a ramp (the same units per time unit).
        end: when a pulse or noise stops, or a ramp stops rising (plant time unit).
        std: standard deviation of a noise disturbance (input unit, or state unit per time
            unit).
        law: ``"gaussian"`` or ``"uniform"`` (noise).
        correlation: AR(1) coefficient of a noise disturbance from step to step, in [0, 1).
    """

    kind: Literal["step", "ramp", "pulse", "noise"]
    on: Literal["input", "state"]
    index: int
    time: float = 0.0
    value: float | None = None
    slope: float | None = None
    end: float | None = None
    std: float | None = None
    law: Literal["gaussian", "uniform"] | None = None
    correlation: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"kind = {self.kind!r}: use one of {list(KINDS)}")
        if self.on not in ("input", "state"):
            raise ConfigError(f"on = {self.on!r}: use 'input' or 'state'")
        if self.index < 0:
            raise ConfigError(f"index = {self.index}: give the 0-based index of the {self.on}")
        if not self.time >= 0:
            raise ConfigError(f"time = {self.time}: give the start time (>= 0) in the plant's "
                              "time unit")
        required, optional = _KEYS[self.kind]
        for key in required:
            if getattr(self, key) is None:
                raise ConfigError(f"{key}: missing; a {self.kind} disturbance needs "
                                  f"{' and '.join(required)}")
        for key in _OPTIONAL:
            if getattr(self, key) is not None and key not in required + optional:
                raise ConfigError(f"{key} = {getattr(self, key)!r}: a {self.kind} disturbance "
                                  f"does not take it (it takes {list(required + optional)})"
                                  + ("; a step with an end is a pulse" if
                                     self.kind == "step" and key == "end" else ""))
        if self.end is not None and not self.end > self.time:
            raise ConfigError(f"end = {self.end}: must come after time = {self.time}")
        if self.std is not None and not self.std >= 0:
            raise ConfigError(f"std = {self.std}: give a standard deviation >= 0")
        if self.correlation is not None and not 0 <= self.correlation < 1:
            raise ConfigError(f"correlation = {self.correlation}: give an AR(1) coefficient "
                              "in [0, 1)")

    def check(self, plant: Plant, duration: float) -> None:
        """The channel exists on ``plant`` and the disturbance starts within the run."""
        size = plant.nu if self.on == "input" else plant.n
        names = [sig.name for sig in (plant.inputs if self.on == "input" else plant.states)]
        if self.index >= size:
            raise ConfigError(f"index = {self.index}: plant {plant.name} has {size} "
                              f"{self.on}s {names}; give 0..{size - 1}")
        if self.time >= duration:
            raise ConfigError(f"time = {self.time}: the run ends at {duration:g} "
                              f"{plant.time_unit}, the disturbance would never act")

    def describe(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}

    def profile(self, t: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """The disturbance at the instants ``t`` (K,); ``rng`` draws a noise disturbance."""
        end = math.inf if self.end is None else self.end
        active = (t >= self.time - 1e-12) & (t < end - 1e-12)
        if self.kind in ("step", "pulse"):
            return np.where(active, float(self.value or 0.0), 0.0)
        if self.kind == "ramp":
            return float(self.slope or 0.0) * np.clip(t - self.time, 0.0, end - self.time)
        if rng is None:
            raise ConfigError("a noise disturbance needs a random stream")
        z = (rng.standard_normal(t.size) if (self.law or "gaussian") == "gaussian"
             else rng.uniform(-math.sqrt(3.0), math.sqrt(3.0), t.size))
        b = float(self.correlation or 0.0)
        if b > 0:
            from scipy.signal import lfilter

            z, _ = lfilter([math.sqrt(1 - b * b)], [1, -b], z,
                           zi=[(1 - math.sqrt(1 - b * b)) * z[0]])
        return np.where(active, float(self.std or 0.0) * z, 0.0)


def realization(disturbances: Sequence[Disturbance], plant: Plant, seed: int,
                t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(D_u (K, s), D_x (K, n))``: the disturbances of a run at the instants ``t`` (K,)."""
    D_u, D_x = np.zeros((t.size, plant.nu)), np.zeros((t.size, plant.n))
    for j, d in enumerate(disturbances):
        rng = (np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(STREAM, j)))
               if d.kind == "noise" else None)
        (D_u if d.on == "input" else D_x)[:, d.index] += d.profile(t, rng)
    return D_u, D_x


def disturbed_step(plant: Plant, dt: float, method: str, substeps: int,
                   **options: Any) -> ca.Function:
    """The true plant's step with disturbance inputs: ``(x, u, w, d_u, d_x) -> x_next`` with
    the drift ``f(x, u + d_u) + d_x`` inside every substep of ``method`` (the discretization
    of :mod:`nmpcbench.core.model`). Interpreted SX: built in about a millisecond, nothing is
    compiled."""
    from nmpcbench.core.model import integrate

    n, s, nw = plant.n, plant.nu, plant.nw
    x, u, w = ca.SX.sym("x", n), ca.SX.sym("u", s), ca.SX.sym("w", nw)
    d_u, d_x = ca.SX.sym("d_u", s), ca.SX.sym("d_x", n)
    x_next = integrate(plant, x, u, w, dt, method, substeps,
                       f=lambda xk, uk: plant.f(xk, uk + d_u) + d_x, **options)
    return ca.Function("F_true", [x, u, w, d_u, d_x], [x_next],
                       ["x", "u", "w", "d_u", "d_x"], ["x_next"])
