"""The plant layer: a symbolic continuous-time plant and its discretization.

A plant module builds a :class:`Plant` once (CasADi Functions for the drift ``f(x, u)`` and the
measurement ``h(x)``, noise, bounds, defaults and the set-point schedule). ``Plant.discretize``
turns it into a :class:`DiscreteModel` -- the one discrete model that controllers, estimators
and the simulator share. Nothing downstream re-derives the model.

Stochastic discretization (the paper's Euler-Maruyama, Kloeden and Platen 1992). The plant's
noise ``w`` is continuous white noise with intensity ``std_w`` (``E[w(t) w(t+tau)] = std_w^2
delta(tau)``) entering additively through ``G``: ``dx = f(x, u) dt + G dW``. A discrete step of
length ``dt`` then adds ``G sqrt(dt) w_k`` with ``w_k`` drawn from the plant's noise model
(std ``std_w``), so the discrete process-noise covariance is ``G diag(std_w^2) G' dt``.

- ``euler``: ``substeps`` Euler steps of the drift; the noise increment of the step is spread
  evenly over them (each adds ``G sqrt(dt) w_k / substeps``), which keeps the step's diffusion
  variance exact and makes ``substeps = 1`` exactly the paper's scheme.
- ``rk4``: ``substeps`` classical RK4 steps of the drift, then the noise increment is added once.
  For additive noise this is a strong order-1 scheme with a 4th-order drift.
- ``collocation``: ``substeps`` collocation elements (implicit Runge-Kutta, options ``degree``
  and ``scheme``), solved inside the expression by a fixed number of Newton iterations
  (:mod:`nmpcbench.core.collocation`); the noise increment is added once, as for ``rk4``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from nmpcbench.core import collocation as _collocation
from nmpcbench.core import constraints as _constraints
from nmpcbench.core import plant_checks as checks
from nmpcbench.core.constraints import Constraint
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.noise import NoiseModel
from nmpcbench.core.reference import Reference

if TYPE_CHECKING:
    from nmpcbench.core.plant_info import PlantInfo

METHODS = ("euler", "rk4", "collocation")


def _older_name(old: str, new: str) -> None:
    warnings.warn(f"nmpcbench: {old} is the older name of .{new}; use .{new}",
                  DeprecationWarning, stacklevel=3)


@dataclass(frozen=True)
class Signal:
    """Name and unit of one state, input or output component."""

    name: str
    unit: str
    description: str = ""


@dataclass(frozen=True, eq=False)
class Plant:
    """A continuous-time stochastic plant with its scenario defaults.

    Attributes:
        name, case: registry name and case of this plant (e.g. ``"quadrotor"``, ``"case2"``).
        problem_id: key of the paper's tuning tables (``parameters.csv``) for this problem.
        states, inputs, outputs: names and units of x (n), u (nu; also ``s``) and y (ny; also
            ``m``).
        f: CasADi Function ``(x, u) -> dx/dt`` in state units per time unit.
        h: CasADi Function ``x -> y`` (noise-free measurement); measurement noise is additive.
        G: ``(n, nw)`` matrix through which the continuous process noise enters.
        process_noise: distribution of ``w`` (dimension nw, std = noise intensity).
        measurement_noise: distribution of the additive measurement noise ``v`` (dimension m).
        u_min, u_max: hard input bounds. x_min, x_max: the plausible state box (where estimators
            and ants may search; leaving it marks a simulated run as diverged).
        dt: default sampling time in ``time_unit``. duration: default simulated time.
        x0, u0: true initial state and the input applied before t = 0 (history, not a
            decision: it may lie outside the input bounds, e.g. do-mpc's u0 = 0; every input the
            loop applies from t = 0 on is clipped into them).
        x_hat0, P0: initial estimate and its covariance, for estimators.
        reference: the set-point schedule of the controlled states.
        stabilizer: optional CasADi Function ``(x, u_prev) -> u_st`` that controllers may add to
            their own output (``u = u_st(x_hat) + u_tr``), e.g. the quadrotor's Appendix A law.
        full_state: the measurement is the noise-free full state (``h(x) = x``, zero noise).
        true_method, true_substeps: default integrator of the true plant in the simulator.
        success_band: allowed |error| per controlled state (state units) at the end of every
            set-point plateau for a run to count as a success (:mod:`nmpcbench.core.outcome`).
        failure_modes: plant-specific :class:`~nmpcbench.core.outcome.FailureMode` s (e.g. quench).
        preview: samples of future reference every controller is shown
            (:meth:`~nmpcbench.core.interfaces.Problem.reference_window` holds the set point
            of step k + preview beyond it), the same for all, and the preview window the
            success test allows before a switch (:mod:`nmpcbench.core.outcome`); None (the
            default): not declared, each controller sees as far as its horizon reaches and the
            success test allows no preview.
        constraints: state and output :class:`~nmpcbench.core.constraints.Constraint` s, hard
            (safety: a violation fails the run) or soft (for the controller), beside the
            plausible box; checked against the signals, the box and x0.
        params: the physical parameters the plant was built with, for records (and, as
            constants, in expressions: :mod:`nmpcbench.core.expressions`).
        objectives: name -> :class:`~nmpcbench.core.objective.Objective`: costs a controller
            may select instead of tracking (``objective = "economic"``).
        criteria: the names of the controlled states the reported criteria (ISE, IAE, ...)
            use, a subset of the controlled states in their order (None: all of them).
    """

    name: str
    case: str
    problem_id: str
    description: str
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    f: ca.Function
    h: ca.Function
    G: np.ndarray
    process_noise: NoiseModel
    measurement_noise: NoiseModel
    u_min: np.ndarray
    u_max: np.ndarray
    x_min: np.ndarray
    x_max: np.ndarray
    dt: float
    duration: float
    x0: np.ndarray
    u0: np.ndarray
    x_hat0: np.ndarray
    P0: np.ndarray
    reference: Reference
    time_unit: str
    stabilizer: ca.Function | None = None
    full_state: bool = False
    true_method: str = "euler"
    true_substeps: int = 1
    success_band: tuple[float, ...] = ()
    failure_modes: tuple = ()
    constraints: tuple[Constraint, ...] = ()
    params: dict = field(default_factory=dict)
    preview: int | None = None
    objectives: dict = field(default_factory=dict)
    criteria: tuple[str, ...] | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    #: fields a study or the CLI may override (everything else is fixed by the plant module)
    OVERRIDABLE = (
        "dt", "duration", "x0", "u0", "x_hat0", "P0", "u_min", "u_max", "x_min", "x_max",
        "true_method", "true_substeps", "success_band", "preview", "criteria",
    )

    def __post_init__(self) -> None:
        """Check the definition and normalize its fields (:mod:`~nmpcbench.core.plant_checks`,
        one ConfigError per bad field)."""
        n, nu, ny = len(self.states), len(self.inputs), len(self.outputs)
        checks.check_function(self.name, "f", self.f, n, nu, ny)
        checks.check_function(self.name, "h", self.h, n, nu, ny)
        self._set("G", checks.noise_gain(self.name, self.G, n))
        checks.check_noise_dims(self)
        for key, size in (("u_min", nu), ("u_max", nu), ("x_min", n), ("x_max", n),
                          ("x0", n), ("u0", nu), ("x_hat0", n)):
            self._set(key, checks.vector(getattr(self, key), size, f"{self.name}.{key}"))
        self._set("P0", checks.covariance(self.name, self.P0, n))
        checks.check_bounds_order(self)
        checks.check_times(self)
        checks.check_initial_states(self)
        checks.check_reference(self)
        self._set("success_band", checks.success_band(self))
        self._set("preview", checks.preview(self.name, self.preview))
        checks.check_true_model(self)
        self._set("constraints", tuple(self.constraints))
        self._set("constraints", _constraints.resolved(self))
        _constraints.check(self)
        checks.check_objectives(self)
        self._set("criteria", checks.criteria(self))

    def _set(self, key: str, value: Any) -> None:
        """Store the normalized ``value`` of field ``key`` (the dataclass is frozen)."""
        object.__setattr__(self, key, value)

    @property
    def criteria_indices(self) -> tuple[int, ...]:
        """Positions, among the controlled states, of those the criteria use."""
        names = [self.states[i].name for i in self.reference.indices]
        return tuple(range(len(names))) if self.criteria is None else tuple(
            names.index(c) for c in self.criteria)

    # sizes ---------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def s(self) -> int:
        """Deprecated: the older name of :attr:`nu` (kept for plugins written against it)."""
        _older_name("Plant.s", "nu")
        return len(self.inputs)

    @property
    def m(self) -> int:
        """Deprecated: the older name of :attr:`ny` (kept for plugins written against it)."""
        _older_name("Plant.m", "ny")
        return len(self.outputs)

    @property
    def nu(self) -> int:
        """Number of inputs u (the field's name; ``s`` is the same, the older name)."""
        return len(self.inputs)

    @property
    def ny(self) -> int:
        """Number of outputs y (the field's name; ``m`` is the same, the older name)."""
        return len(self.outputs)

    @property
    def nw(self) -> int:
        return self.G.shape[1]

    @property
    def n_steps(self) -> int:
        """Number of control steps in ``duration``."""
        return int(round(self.duration / self.dt))

    # derived objects -----------------------------------------------------------------------
    @property
    def info(self) -> PlantInfo:
        """The plant's typed description for run records
        (:class:`~nmpcbench.core.plant_info.PlantInfo`), built once."""
        if "info" not in self._cache:
            from nmpcbench.core.plant_info import PlantInfo

            self._cache["info"] = PlantInfo.of(self)
        return self._cache["info"]

    def with_overrides(self, constraints: tuple[Constraint, ...] | None = None,
                       **overrides: Any) -> Plant:
        """A copy with some scenario fields replaced (see ``OVERRIDABLE``) and, if given, other
        ``constraints``; validated once, together."""
        unknown = sorted(set(overrides) - set(self.OVERRIDABLE))
        if unknown:
            raise ConfigError(
                f"plant {self.name}: cannot override {unknown}; overridable fields are "
                f"{list(self.OVERRIDABLE)}"
            )
        if constraints is not None:
            overrides["constraints"] = tuple(constraints)
        return replace(self, _cache={}, **overrides) if overrides else self

    def with_constraints(self, constraints: tuple[Constraint, ...]) -> Plant:
        """The same plant with other state and output constraints (validated)."""
        return replace(self, constraints=tuple(constraints), _cache={})

    def with_noise_kind(self, kind: str) -> Plant:
        """The same plant with Gaussian or uniform noise of the same standard deviations."""
        return replace(
            self,
            process_noise=self.process_noise.with_kind(kind),
            measurement_noise=self.measurement_noise.with_kind(kind),
            _cache={},
        )

    def discretize(
        self, dt: float | None = None, method: str = "euler", substeps: int = 1,
        **options: Any,
    ) -> DiscreteModel:
        """The discrete model ``x+ = F(x, u, w)``, ``y = H(x, v)``; built once per arguments.
        ``options``: the method's own settings (collocation: ``degree``, ``scheme``)."""
        dt = self.dt if dt is None else float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"discretize: dt = {dt} must be a positive number")
        if method not in METHODS:
            raise ConfigError(f"discretize: method {method!r} is unknown; use one of {METHODS}")
        if int(substeps) != substeps or substeps < 1:
            raise ConfigError(f"discretize: substeps = {substeps} must be an integer >= 1")
        options = method_options(method, options)
        key = (dt, method, int(substeps), *sorted(options.items()))
        if key not in self._cache:
            self._cache[key] = DiscreteModel._build(self, dt, method, int(substeps), options)
        return self._cache[key]

    def describe(self) -> dict:
        """A JSON-friendly summary for run records."""
        return {
            "name": self.name, "case": self.case, "problem_id": self.problem_id,
            "dt": self.dt, "duration": self.duration, "time_unit": self.time_unit,
            "noise": self.process_noise.kind,
            "process_noise_std": list(self.process_noise.std),
            "measurement_noise_std": list(self.measurement_noise.std),
            "x0": self.x0.tolist(), "u0": self.u0.tolist(), "x_hat0": self.x_hat0.tolist(),
            "u_min": self.u_min.tolist(), "u_max": self.u_max.tolist(),
            "constraints": [c.describe() for c in self.constraints],
            "params": {k: v for k, v in self.params.items() if np.isscalar(v) or
                       isinstance(v, str)},
            **({} if self.preview is None else {"preview": self.preview}),
            **({} if self.criteria is None else {"criteria": list(self.criteria)}),
        }


@dataclass(frozen=True, eq=False)
class DiscreteModel:
    """The discrete-time model shared by the simulator, controllers and estimators.

    CasADi Functions (column vectors; batched forms take one sample per column):
        F: ``(x[n], u[nu], w[nw]) -> x_next[n]``.
        H: ``(x[n], v[ny]) -> y[ny]`` with ``y = h(x) + v``.
        F_jac: ``(x, u, w) -> (A = dF/dx, B = dF/du, Gw = dF/dw)``.
        H_jac: ``x -> C = dh/dx``.
        F_map(N), H_map(N): ``F``/``H`` over N samples in one call (``Function.map``).
    """

    plant: Plant
    dt: float
    method: str
    substeps: int
    F: ca.Function
    H: ca.Function
    F_jac: ca.Function
    H_jac: ca.Function
    options: dict = field(default_factory=dict)  # the method's own settings (method_options)
    _maps: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def choice(self) -> dict[str, Any]:
        """``{"method", "substeps", **options}``: the discretization, for records."""
        return {"method": self.method, "substeps": self.substeps, **self.options}

    @staticmethod
    def _build(plant: Plant, dt: float, method: str, substeps: int,
               options: dict[str, Any]) -> DiscreteModel:
        n, nu, ny, nw = plant.n, plant.nu, plant.ny, plant.nw
        x, u = ca.SX.sym("x", n), ca.SX.sym("u", nu)
        w, v = ca.SX.sym("w", nw), ca.SX.sym("v", ny)
        xk = integrate(plant, x, u, w, dt, method, substeps, **options)
        F = ca.Function("F", [x, u, w], [xk], ["x", "u", "w"], ["x_next"])
        y = plant.h(x) + v
        H = ca.Function("H", [x, v], [y], ["x", "v"], ["y"])
        F_jac = ca.Function(
            "F_jac", [x, u, w], [ca.jacobian(xk, x), ca.jacobian(xk, u), ca.jacobian(xk, w)],
            ["x", "u", "w"], ["A", "B", "Gw"],
        )
        H_jac = ca.Function("H_jac", [x], [ca.jacobian(plant.h(x), x)], ["x"], ["C"])
        return DiscreteModel(plant, dt, method, substeps, F, H, F_jac, H_jac, dict(options))

    # sizes -------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        return self.plant.n

    @property
    def s(self) -> int:
        """Deprecated: the older name of :attr:`nu`."""
        _older_name("DiscreteModel.s", "nu")
        return self.plant.nu

    @property
    def m(self) -> int:
        """Deprecated: the older name of :attr:`ny`."""
        _older_name("DiscreteModel.m", "ny")
        return self.plant.ny

    @property
    def nu(self) -> int:
        """Number of inputs u (``s``, the older name)."""
        return self.plant.nu

    @property
    def ny(self) -> int:
        """Number of outputs y (``m``, the older name)."""
        return self.plant.ny

    @property
    def nw(self) -> int:
        return self.plant.nw

    @property
    def Q(self) -> np.ndarray:
        """Discrete process-noise covariance ``G diag(std_w^2) G' dt`` (state units^2)."""
        G = self.plant.G
        return G @ self.plant.process_noise.cov @ G.T * self.dt

    @property
    def R(self) -> np.ndarray:
        """Measurement-noise covariance ``diag(std_v^2)`` (output units^2)."""
        return self.plant.measurement_noise.cov

    # batched forms -------------------------------------------------------------------------
    def F_map(self, N: int) -> ca.Function:
        """``F`` over N samples: ``(x[n,N], u[nu,N] or [nu,1], w[nw,N]) -> x_next[n,N]``."""
        key = ("F", int(N))
        if key not in self._maps:
            self._maps[key] = self.F.map(int(N))
        return self._maps[key]

    def H_map(self, N: int) -> ca.Function:
        """``H`` over N samples: ``(x[n,N], v[ny,N]) -> y[ny,N]``."""
        key = ("H", int(N))
        if key not in self._maps:
            self._maps[key] = self.H.map(int(N))
        return self._maps[key]

    # numpy conveniences (one call each; not for inner loops over samples) -----------------
    def step(self, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """One step ``F(x, u, w)`` on 1-D numpy arrays (``w = 0`` if omitted)."""
        w = np.zeros(self.nw) if w is None else w
        return np.asarray(self.F(x, u, w)).reshape(-1)

    def measure(self, x: np.ndarray, v: np.ndarray | None = None) -> np.ndarray:
        """``H(x, v)`` on 1-D numpy arrays (``v = 0`` if omitted)."""
        v = np.zeros(self.ny) if v is None else v
        return np.asarray(self.H(x, v)).reshape(-1)

    def step_batch(self, X: np.ndarray, U: np.ndarray, W: np.ndarray | None = None) -> np.ndarray:
        """``F`` over rows: ``X (N, n)``, ``U (N, nu)`` or ``(nu,)``, ``W (N, nw)`` ->
        ``(N, n)``."""
        X = np.atleast_2d(X)
        N = X.shape[0]
        U = np.broadcast_to(np.atleast_2d(U), (N, self.nu))
        W = np.zeros((N, self.nw)) if W is None else W
        return np.asarray(self.F_map(N)(X.T, U.T, np.atleast_2d(W).T)).T

    def measure_batch(self, X: np.ndarray, V: np.ndarray | None = None) -> np.ndarray:
        """``H`` over rows: ``X (N, n)`` -> ``(N, ny)``."""
        X = np.atleast_2d(X)
        V = np.zeros((X.shape[0], self.ny)) if V is None else V
        return np.asarray(self.H_map(X.shape[0])(X.T, np.atleast_2d(V).T)).T


def method_options(method: str, options: dict[str, Any]) -> dict[str, Any]:
    """The canonical settings of ``method`` (collocation: ``degree`` and ``scheme`` with
    their defaults; euler and rk4 take none); a ConfigError for anything else."""
    if method == "collocation":
        unknown = sorted(set(options) - {"degree", "scheme"})
        if unknown:
            raise ConfigError(f"discretize: collocation takes degree and scheme, not {unknown}")
        return _collocation.options(**options)
    if options:
        raise ConfigError(f"discretize: method {method!r} takes no {sorted(options)}")
    return {}


def integrate(plant: Plant, x: Any, u: Any, w: Any, dt: float, method: str, substeps: int,
              f: Callable[[Any, Any], Any] | None = None, **options: Any) -> Any:
    """One sampling interval of the stochastic discretization (module docstring) as a
    symbolic expression: ``x_next`` from ``x``, the held input ``u`` and the noise sample
    ``w``, with the drift ``f`` (default ``plant.f``; the simulator passes a disturbed one);
    ``options``: the method's settings (:func:`method_options`)."""
    f = plant.f if f is None else f
    n, nw = plant.n, plant.nw
    h_sub = dt / substeps
    noise = ca.DM(plant.G) @ w * np.sqrt(dt) if nw else ca.SX.zeros(n)
    if method == "collocation":
        return _collocation.step(f, x, u, dt, substeps,
                                 **method_options(method, options)) + noise
    method_options(method, options)
    xk = x
    for _ in range(substeps):
        if method == "euler":
            xk = xk + h_sub * f(xk, u) + noise / substeps
        else:
            k1 = f(xk, u)
            k2 = f(xk + h_sub / 2 * k1, u)
            k3 = f(xk + h_sub / 2 * k2, u)
            k4 = f(xk + h_sub * k3, u)
            xk = xk + h_sub / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if method == "rk4":
        xk = xk + noise
    return xk


def measured_states(plant: Plant) -> dict[int, int]:
    """State index -> output index for outputs that are exactly one state (h linear, unit)."""
    C = np.asarray(ca.Function("C", [x := ca.SX.sym("x", plant.n)],
                               [ca.jacobian(plant.h(x), x)])(plant.x0))
    out = {}
    for j in range(plant.ny):
        nz = np.flatnonzero(np.abs(C[j]) > 0)
        if nz.size == 1 and np.isclose(C[j, nz[0]], 1.0):
            out[int(nz[0])] = j
    return out
