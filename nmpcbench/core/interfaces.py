"""The contracts between the simulator and what plugs into it: Problem, Step, Controller,
Estimator (and ParticleEstimator, the estimators that expose a weighted cloud).

Construction apart from execution, in three calls:

- ``build(problem)``: everything that depends only on the configuration and the problem --
  CasADi Functions, solvers, compiled code, buffers, designs, plant-dependent checks. Called
  once per (configuration, plant variant, duration); draws no random numbers.
- ``reset(rng)``: one episode -- initial estimate, warm start, the random stream, counters.
  Everything an episode mutates is re-initialized here, so a run after ``reset(rng)`` is bit
  for bit the run of a freshly built object, and a reset is cheap (well below a millisecond
  for the shipped controllers).
- ``step(k, y)`` / ``update(k, y, u_prev)``: only evaluate.

The plugin contract is these Protocols and nothing else: a controller or estimator class
declares its parameters (``Config``, a frozen dataclass), a one-line ``summary`` and the
methods of its protocol; its instances hold the attributes the protocol annotates
(``needs_true_state``; ``P`` for an estimator). Two capabilities are optional, each its own
Protocol: :class:`Describes` (``describe()``, facts recorded with every run) and
:class:`DeclaresSpace` (``tune_space``, the default search space of tuning); read them with
:func:`described` and :func:`declared_space_of`. The registry's ``check_plugin`` checks a
class against exactly these declarations (:func:`members`), :func:`check_built` the instance
attributes once built.
"""

from __future__ import annotations

import functools
import inspect
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from nmpcbench.core.errors import ConfigError, MeasurementError
from nmpcbench.core.model import DiscreteModel, Plant


@dataclass(frozen=True, eq=False)
class Problem:
    """What a controller is told about the task at build.

    Attributes:
        plant: the plant (bounds, noise, reference schedule, defaults, stabilizer).
        model: the discrete model the controller should use (shared, built once).
        n_steps: number of control steps of the run.
    """

    plant: Plant
    model: DiscreteModel
    n_steps: int
    _ref_table: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # reference at every step index, with room for the longest sensible horizon
        steps = np.arange(self.n_steps + 1 + 512)
        table = np.ascontiguousarray(self.plant.reference.at(steps * self.dt), dtype=float)
        table.setflags(write=False)  # windows are views into it (reference_window)
        object.__setattr__(self, "_ref_table", table)

    @property
    def dt(self) -> float:
        return self.model.dt

    @property
    def controlled(self) -> tuple[int, ...]:
        """Indices of the controlled states."""
        return self.plant.reference.indices

    @property
    def preview(self) -> int | None:
        """Samples of future reference every controller is shown (the plant's scenario field;
        None: not declared, as far as a controller asks)."""
        return self.plant.preview

    def reference_window(self, k: int, count: int, now: int | None = None) -> np.ndarray:
        """Set points at steps ``k, k+1, ..., k+count-1``; shape ``(count, n_controlled)``.

        ``now`` is the current step (default ``k``). Where the plant declares a ``preview`` of
        P samples, the set points after step ``now + P`` are not shown: the one at ``now + P``
        is held instead, for every controller alike. Beyond the end of the run the last set
        point is held. The window is a read-only view where it lies within the table and the
        preview (copy it to change it).
        """
        table = self._ref_table
        last = table.shape[0] - 1
        p = self.plant.preview
        if p is not None:
            last = min(last, max((k if now is None else now) + p, 0))
        if 0 <= k and k + count - 1 <= last:
            return table[k:k + count]
        idx = np.clip(np.arange(k, k + count), 0, last)
        return table[idx]


@dataclass(frozen=True)
class Step:
    """A controller's answer at one step.

    Attributes:
        u: input to apply now, shape (s,), in the plant's input units.
        x_hat: the controller's state estimate at this step (NaN where it has none), shape (n,).
        info: small JSON-friendly diagnostics (solver status, iterations, ...).
    """

    u: np.ndarray
    x_hat: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """A closed-loop controller, including its estimator.

    ``needs_true_state`` (valid after ``build``): if True the simulator passes the true state
    x(k) to ``step`` instead of the measurement y(k) (e.g. the paper's quadrotor case 1, or the
    ``true`` estimator).
    """

    #: its parameters: a frozen dataclass (validated from a study's table or ``--set``)
    Config: ClassVar[type]
    #: one line for ``nmpcbench list``
    summary: ClassVar[str]
    needs_true_state: bool

    def build(self, problem: Problem) -> None:
        """Construct everything for ``problem`` (its ``model`` is the controller's model)."""
        ...

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode with the controller's own random stream ``rng``."""
        ...

    def step(self, k: int, y: np.ndarray) -> Step:
        """The input for step k given the measurement (or true state) ``y``."""
        ...


@runtime_checkable
class Estimator(Protocol):
    """A recursive state estimator.

    ``update(k, y, u_prev)`` takes the measurement y(k) and the input applied over the previous
    step (u(k-1); ``u0`` at k = 0) and returns x_hat(k|k). ``P`` is its covariance, or None.
    """

    #: its parameters: a frozen dataclass
    Config: ClassVar[type]
    #: one line for ``nmpcbench list``
    summary: ClassVar[str]
    needs_true_state: bool
    P: np.ndarray | None

    def build(self, problem: Problem) -> None:
        ...

    def reset(self, rng: np.random.Generator) -> None:
        ...

    def update(self, k: int, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        ...


@runtime_checkable
class Describes(Protocol):
    """Optional: a controller or estimator that reports facts about itself (its configuration,
    defaults it derived from the plant at build), recorded with every run."""

    def describe(self) -> dict[str, Any]:
        """JSON-friendly facts, valid after ``build``."""
        ...


@runtime_checkable
class DeclaresSpace(Protocol):
    """Optional: a controller class that declares its default tuning search space,
    ``parameter -> (low, high)`` or ``parameter -> {"low", "high", "log", ...}``
    (:mod:`nmpcbench.plugins.space`)."""

    tune_space: ClassVar[Mapping[str, Any]]


#: the protocol a plugin of each kind follows, and the optional ones any plugin may
PROTOCOLS: dict[str, type] = {"controller": Controller, "estimator": Estimator}
OPTIONAL: tuple[type, ...] = (Describes, DeclaresSpace)


@dataclass(frozen=True)
class Members:
    """What a protocol declares: class attributes (``ClassVar``), instance attributes and
    methods (name -> the arguments they take after ``self``)."""

    class_attributes: tuple[str, ...]
    instance_attributes: tuple[str, ...]
    methods: dict[str, tuple[str, ...]]


@functools.cache
def members(protocol: type) -> Members:
    """The members ``protocol`` (and the protocols it extends) declares."""
    hints = typing.get_type_hints(protocol)
    cls_attrs = tuple(k for k, v in hints.items() if typing.get_origin(v) is ClassVar)
    inst_attrs = tuple(k for k in hints if k not in cls_attrs)
    methods: dict[str, tuple[str, ...]] = {}
    for base in reversed(protocol.__mro__):
        if base in (object, typing.Protocol, typing.Generic) or not getattr(
                base, "_is_protocol", False):
            continue
        for k, v in vars(base).items():
            if inspect.isfunction(v) and not k.startswith("_"):
                methods[k] = tuple(inspect.signature(v).parameters)[1:]
    return Members(cls_attrs, inst_attrs, methods)

def check_built(plugin: Any, protocol: type, who: str) -> None:
    """Raise a :class:`ConfigError` unless the built ``plugin`` holds the instance attributes
    ``protocol`` declares (``needs_true_state``; ``P`` for an estimator)."""
    missing = [a for a in members(protocol).instance_attributes if not hasattr(plugin, a)]
    if missing:
        raise ConfigError(f"{who} ({type(plugin).__module__}.{type(plugin).__qualname__}) has "
                          f"no {missing} after build; set them in __init__ or build (the "
                          f"{protocol.__name__} protocol, nmpcbench.core.interfaces)")


def describes(plugin: Any) -> bool:
    """Whether ``plugin`` follows :class:`Describes` (tested on its member: an ``isinstance``
    against a runtime Protocol costs ~50 us, too much once per run)."""
    return callable(getattr(plugin, "describe", None))


def described(plugin: Any) -> dict[str, Any]:
    """What a built controller or estimator reports (:class:`Describes`), or ``{}``."""
    return dict(plugin.describe() or {}) if describes(plugin) else {}


def declared_space_of(cls: Any) -> Mapping[str, Any] | None:
    """The search space a controller class declares (:class:`DeclaresSpace`), or None."""
    return getattr(cls, "tune_space", None) or None


@dataclass(frozen=True, eq=False)
class WeightedCloud:
    """A particle estimator's current belief.

    Attributes:
        X: (N, n) particles, state units (a view: copy what you keep past the next update).
        w: (N,) normalized weights (non-negative, summing to one).
    """

    X: np.ndarray
    w: np.ndarray


@runtime_checkable
class ParticleEstimator(Estimator, Protocol):
    """An estimator whose belief is a weighted particle cloud (e.g. the particle filter);
    controllers that sample initial states from the belief (PF-MPC) use ``cloud()``."""

    def cloud(self) -> WeightedCloud:
        """The weighted cloud after the last ``update``."""
        ...


def check_measurement(y: np.ndarray, size: int, k: int, who: str) -> np.ndarray:
    """``y`` as a float vector of ``size`` entries, or a :class:`MeasurementError`."""
    y = np.asarray(y, dtype=float).reshape(-1)
    if y.size != size:
        raise MeasurementError(
            f"{who}: measurement at step {k} has {y.size} entries, expected {size}; pass the "
            "plant's output vector (or the state if the controller needs the true state)"
        )
    # (a Python loop over a short vector is several times faster than np.isfinite(y).all())
    if not (all(map(math.isfinite, y.tolist())) if y.size <= 64 else np.isfinite(y).all()):
        raise MeasurementError(
            f"{who}: measurement at step {k} contains NaN or inf ({y.tolist()}); drop the "
            "sample or hold the last valid one before calling step"
        )
    return y
