"""The closed loop: true plant + measurement + controller, with timing of every step.

:class:`ClosedLoop` builds once (the problem, ``controller.build``, the buffered plant and
measurement) and runs an episode per seed (``controller.reset``, then the steps);
:func:`simulate` is one build and one run.

Randomness: the run's ``seed`` alone fixes the plant's process and measurement noise (drawn up
front from ``SeedSequence(seed, spawn_key=(0, i))``), and the controller gets its own stream
``SeedSequence(seed, spawn_key=(1,))``. With the same seed every controller faces the same noise
realization (paired comparisons, common random numbers), and a run is reproducible bit for bit
on one machine and evaluation path.

Divergence: if the true state becomes non-finite or leaves the plant's plausible box, the run
stops, is marked ``diverged`` with the step, and the remaining samples are NaN. It never raises.

The true plant of a run (:meth:`ClosedLoop.run`): by default the loop's plant, discretized as
the scenario says (``true_method``, ``true_substeps``). A run may instead face another true
plant (model mismatch, :mod:`nmpcbench.core.mismatch`: the same signals, other parameters) and
disturbances (:mod:`nmpcbench.core.disturbance`) the controller does not see; a true plant is
built from its ``f`` as interpreted CasADi Functions (no compilation) the first time a run
needs it and kept with the loop for the next runs (the most recently used few), while the
built controller keeps its nominal model. Constraint violations
(:mod:`nmpcbench.core.constraints`) are measured on the true state and the true noise-free
output.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from nmpcbench.core import constraints as _constraints
from nmpcbench.core import disturbance as _disturbance
from nmpcbench.core.buffers import BufferedFunction, densified
from nmpcbench.core.disturbance import Disturbance
from nmpcbench.core.errors import ConfigError, NmpcbenchError
from nmpcbench.core.interfaces import Controller, Problem, check_built, described, describes
from nmpcbench.core.model import DiscreteModel, Plant
from nmpcbench.core.plant_info import PlantInfo


@dataclass(frozen=True, eq=False)
class RunResult:
    """One closed-loop run. K = number of steps; times in the plant's time unit.

    Attributes:
        t: (K+1,) sampling instants of the true state.
        x: (K+1, n) true states; x[k+1] results from u[k].
        x_hat: (K, n) controller's estimate at step k (NaN where it gave none).
        y: (K, m) measurements handed to the controller at step k.
        u: (K, s) applied inputs (after the simulator enforced the bounds).
        r: (K+1, n_controlled) set points at t.
        step_time: (K,) wall time of each ``controller.step`` call, seconds.
        status: ``"ok"`` or ``"diverged"``.
        diverged_at: index of the first bad state sample, or None.
        n_clipped: steps at which the controller's input violated the bounds and was clipped.
        info: per-step ``Step.info`` dicts.
        plant: the typed description of the loop's plant (names, units, controlled states,
            scale, band, u0, constraints: :class:`~nmpcbench.core.plant_info.PlantInfo`).
        meta: the run's other facts: controller (class and ``describe()``), seed, the
            prediction and true models, the true parameters of a model-mismatch run and the
            disturbances.
        reset_time: wall time of ``controller.reset``, seconds.
        loop_time: wall time of the whole episode (reset, steps and the simulator), seconds.
        violation: (K+1, n_constraints) violation of each of the plant's constraints at t
            (:mod:`nmpcbench.core.constraints`; NaN after a divergence).
        d_u, d_x: (K, s) and (K, n) the disturbances on the inputs and in the drift at step k,
            or None for a run without disturbances.
    """

    t: np.ndarray
    x: np.ndarray
    x_hat: np.ndarray
    y: np.ndarray
    u: np.ndarray
    r: np.ndarray
    step_time: np.ndarray
    status: str
    diverged_at: int | None
    n_clipped: int
    info: tuple[dict, ...]
    plant: PlantInfo
    meta: dict = field(default_factory=dict)
    message: str = ""
    reset_time: float = float("nan")
    loop_time: float = float("nan")
    violation: np.ndarray | None = None
    d_u: np.ndarray | None = None
    d_x: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return self.u.shape[0]


def noise_realization(plant: Plant, seed: int, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The plant's process noise W (n_steps, nw) and measurement noise V (n_steps, m) for
    ``seed``; independent of any controller."""
    # separate streams keep every prefix equal: a longer run extends a shorter one's noise
    w_rng, v_rng = (np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0, i)))
                    for i in (0, 1))
    return plant.process_noise.sample(w_rng, n_steps), plant.measurement_noise.sample(v_rng,
                                                                                     n_steps)


def controller_rng(seed: int) -> np.random.Generator:
    """The controller's own random stream for ``seed`` (independent of the plant noise)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(1,)))


def prediction_model(plant: Plant, model: Mapping[str, Any] | None) -> DiscreteModel | None:
    """The controller's discrete model for a ``{"method", "substeps"[, "degree", "scheme"]}``
    choice (None: the plant's default discretization)."""
    if not model:
        return None
    options = {k: v for k, v in model.items() if k not in ("method", "substeps")}
    return plant.discretize(None, str(model.get("method", "euler")),
                            int(model.get("substeps", 1)), **options)


def make_problem(
    plant: Plant, *, duration: float | None = None, model: DiscreteModel | None = None
) -> Problem:
    """The problem a controller sees: the plant, the (shared) controller model, the steps."""
    duration = plant.duration if duration is None else float(duration)
    if not (np.isfinite(duration) and duration >= plant.dt):
        raise ConfigError(f"duration = {duration} must be at least one sampling time {plant.dt}")
    model = plant.discretize() if model is None else model
    return Problem(plant, model, int(round(duration / model.dt)))


@dataclass(frozen=True, eq=False)
class _Truth:
    """The true plant of a run, bound to buffers: its step (``(x, u, w)``, or ``(x, u, w, d_u,
    d_x)`` when ``disturbed``), its measurement and its constrained signals over a run."""

    plant: Plant
    F: BufferedFunction
    H: BufferedFunction
    disturbed: bool
    signals: BufferedFunction | None


@dataclass(frozen=True, eq=False)
class _Episode:
    """What a run draws before its first step: its true plant (bound to buffers), the process
    noise W (K, nw) and measurement noise V (K, ny), the disturbances D_u (K, nu) and D_x
    (K, nx) or None."""

    truth: _Truth
    W: np.ndarray
    V: np.ndarray
    D_u: np.ndarray | None
    D_x: np.ndarray | None


@dataclass(eq=False)
class _Trace:
    """What the steps of a run record (filled by :meth:`ClosedLoop._steps`)."""

    x: np.ndarray
    x_hat: np.ndarray
    y: np.ndarray
    u: np.ndarray
    step_time: np.ndarray
    infos: list[dict] = field(default_factory=list)
    status: str = "ok"
    diverged_at: int | None = None
    n_clipped: int = 0
    message: str = ""


class ClosedLoop:
    """A plant and a controller, built once, run for as many seeds as needed.

    Construction (here): the :class:`Problem`, ``controller.build(problem)``, and the true
    plant's ``F``, the measurement ``H`` and the constrained signals bound to preallocated
    buffers (interpreted, so the numbers are those of ordinary ``F(...)`` calls, bit for bit,
    without their call overhead).
    :meth:`run` resets the controller with the seed's stream and runs one episode; a run is
    bit-identical to the same run of a freshly built loop.

    The controller belongs to the loop: building it again for another problem invalidates
    this loop, and one loop runs in one thread at a time (make a loop per thread).

    Args:
        plant: the plant (its defaults give x0, u0, bounds, reference, duration).
        controller: any object following the :class:`Controller` protocol (built here).
        duration: simulated time in the plant's time unit (default ``plant.duration``).
        model: the controller's discrete model (default ``plant.discretize()``).
        true_model: the true plant's discretization (default: the plant's ``true_method``
            and ``true_substeps`` at the same dt; identical to ``model`` unless those differ).
    """

    #: true plants (with their buffers) kept for reuse, the ones used last
    TRUTH_CACHE = 4

    def __init__(
        self,
        plant: Plant,
        controller: Controller,
        *,
        duration: float | None = None,
        model: DiscreteModel | None = None,
        true_model: DiscreteModel | None = None,
    ) -> None:
        self.plant, self.controller = plant, controller
        self.problem = problem = make_problem(plant, duration=duration, model=model)
        model = problem.model
        if true_model is None:
            true_model = plant.discretize(model.dt, plant.true_method, plant.true_substeps)
        self.model, self.true_model = model, true_model
        controller.build(problem)
        check_built(controller, Controller, type(controller).__name__)
        K = problem.n_steps
        self._nominal = _Truth(
            plant, BufferedFunction(densified(true_model.F)),  # (x, u, w) -> x_next
            BufferedFunction(densified(model.H)), False,  # (x, v) -> y
            self._signals(plant.h) if plant.constraints else None)
        self._truths: dict[tuple[Plant | None, bool], _Truth] = {}
        self.t = np.arange(K + 1) * model.dt
        self.r = plant.reference.at(self.t)
        self._meta: dict[str, Any] = {
            "controller": type(controller).__name__,
            "true_model": true_model.choice,
            "model": model.choice,
        }
        if plant.criteria is not None:  # the controlled states the criteria use
            self._meta.update(criteria=list(plant.criteria),
                              criteria_columns=list(plant.criteria_indices))

    def _signals(self, h: ca.Function) -> BufferedFunction:
        """The constrained signals over every sample of a run, ``(X (n, K+1), U (s, K+1)) ->
        Z``, bound to buffers (numpy ``(K+1, n)`` and ``(K+1, s)`` in, ``(K+1, n_constraints)``
        out; U: the input that led to each state, :func:`~nmpcbench.core.constraints.
        inputs_before`)."""
        fn = _constraints.signal_function(self.plant, h=h)
        return BufferedFunction(densified(fn.map(self.problem.n_steps + 1)))

    def _truth(self, true_plant: Plant | None, disturbed: bool) -> _Truth:
        """The run's true plant bound to buffers: the loop's own, or built now (and kept)."""
        if true_plant is None and not disturbed:
            return self._nominal
        key = (true_plant, disturbed)
        if key in self._truths:
            self._truths[key] = self._truths.pop(key)  # most recently used last
            return self._truths[key]
        truth_plant = self.plant if true_plant is None else true_plant
        if true_plant is not None:
            sizes = [(p.n, p.nu, p.ny, p.nw) for p in (self.plant, true_plant)]
            if sizes[0] != sizes[1]:
                raise ConfigError(
                    f"true plant {true_plant.name}: (states, inputs, outputs, noise inputs) = "
                    f"{sizes[1]} differ from the loop's plant's {sizes[0]}; model mismatch "
                    "changes parameters, not the signals")
        tm = self.true_model
        if true_plant is None:  # disturbances on the loop's own plant
            F = BufferedFunction(densified(_disturbance.disturbed_step(
                truth_plant, tm.dt, tm.method, tm.substeps, **tm.options)))
            truth = _Truth(truth_plant, F, self._nominal.H, True, self._nominal.signals)
        else:  # another true plant: its step (always with disturbance inputs) and output
            F = BufferedFunction(densified(_disturbance.disturbed_step(
                truth_plant, tm.dt, tm.method, tm.substeps, **tm.options)))
            xs, vs = ca.SX.sym("x", truth_plant.n), ca.SX.sym("v", truth_plant.ny)
            H = BufferedFunction(densified(ca.Function("H_true", [xs, vs],
                                                       [truth_plant.h(xs) + vs])))
            truth = _Truth(truth_plant, F, H, True, self._signals(truth_plant.h)
                           if self.plant.constraints else None)
        self._truths[key] = truth
        while len(self._truths) > self.TRUTH_CACHE:
            self._truths.pop(next(iter(self._truths)))
        return truth

    def run(self, seed: int = 0, *, true_plant: Plant | None = None,
            disturbances: Sequence[Disturbance] = (),
            progress: Callable[[int, int], None] | None = None) -> RunResult:
        """One episode for ``seed`` (plant noise and the controller's stream): its inputs
        (the true plant, noise and disturbances), the controller's reset, the steps, the
        record.

        Args:
            seed: fixes the plant noise, the disturbances' noise and the controller's stream.
            true_plant: the plant the run really faces (model mismatch: the same signals,
                other parameters); default the loop's plant. Its dynamics, measurement, ``G``
                and noise levels are used; the scenario (x0, bounds, set points, constraints,
                duration) stays the loop's. The controller keeps its nominal model.
            disturbances: disturbances on the true plant the controller does not see.
            progress: called as ``progress(k, K)`` after each step.
        """
        t_start = time.perf_counter()
        episode = self._episode(seed, true_plant, disturbances)
        t_reset = time.perf_counter()
        self.controller.reset(controller_rng(seed))
        reset_time = time.perf_counter() - t_reset
        trace = self._steps(episode, progress)
        meta = self._run_meta(seed, true_plant, disturbances)
        violation = self._violation(episode, trace.x, trace.u)
        return RunResult(
            t=self.t.copy(), x=trace.x, x_hat=trace.x_hat, y=trace.y, u=trace.u,
            r=self.r.copy(), step_time=trace.step_time, status=trace.status,
            diverged_at=trace.diverged_at, n_clipped=trace.n_clipped, info=tuple(trace.infos),
            plant=self.plant.info, meta=meta, message=trace.message, reset_time=reset_time,
            loop_time=time.perf_counter() - t_start, violation=violation,
            d_u=episode.D_u, d_x=episode.D_x,
        )

    def _episode(self, seed: int, true_plant: Plant | None,
                 disturbances: Sequence[Disturbance]) -> _Episode:
        """The run's inputs: its true plant and the noise and disturbances drawn for
        ``seed``."""
        plant, K = self.plant, self.problem.n_steps
        truth = self._truth(true_plant, bool(disturbances))
        W, V = noise_realization(truth.plant, seed, K)
        D_u = D_x = None
        if disturbances:
            for d in disturbances:
                d.check(plant, float(self.t[-1]))
            D_u, D_x = _disturbance.realization(disturbances, plant, seed, self.t[:K])
        return _Episode(truth, W, V, D_u, D_x)

    def _steps(self, episode: _Episode,
               progress: Callable[[int, int], None] | None) -> _Trace:
        """The closed loop, step by step: measure, ``controller.step`` (timed), clip the
        input, advance the true plant; stop where the state leaves the plausible box."""
        plant, controller = self.plant, self.controller
        K, n, s, m = self.problem.n_steps, plant.n, plant.nu, plant.ny
        tr = _Trace(x=np.full((K + 1, n), np.nan), x_hat=np.full((K, n), np.nan),
                    y=np.full((K, m), np.nan), u=np.full((K, s), np.nan),
                    step_time=np.full(K, np.nan))
        x, x_hat, y, u, step_time, infos = tr.x, tr.x_hat, tr.y, tr.u, tr.step_time, tr.infos
        x[0] = plant.x0
        W, V, D_u, D_x = episode.W, episode.V, episode.D_u, episode.D_x
        F, H = episode.truth.F, episode.truth.H
        f_x, f_u, f_w = (a.reshape(-1) for a in F.inputs[:3])
        f_du, f_dx = ((a.reshape(-1) for a in F.inputs[3:]) if episode.truth.disturbed
                      else (None, None))
        f_next = F.outputs[0].reshape(-1)
        h_x, h_v = (a.reshape(-1) for a in H.inputs)
        h_y = H.outputs[0].reshape(-1)
        u_min, u_max = plant.u_min, plant.u_max
        # per-step checks on Python floats (a few entries: cheaper than numpy calls); the
        # same comparisons, and NaN fails every one of them
        box = list(zip(plant.x_min.tolist(), plant.x_max.tolist(), strict=True))
        isfinite = math.isfinite
        true_state = controller.needs_true_state
        perf = time.perf_counter
        n_clipped = 0
        for k in range(K):
            xk, yk = x[k], y[k]
            h_x[:] = xk
            h_v[:] = V[k]
            H()
            yk[:] = h_y
            obs = xk.copy() if true_state else yk.copy()
            t0 = perf()
            st = controller.step(k, obs)
            step_time[k] = perf() - t0
            uk = np.asarray(st.u, dtype=float).reshape(-1)
            u_list = uk.tolist()
            if uk.size != s or not all(map(isfinite, u_list)):
                raise self._bad_input(k, u_list)
            clipped = np.minimum(np.maximum(uk, u_min), u_max)
            n_clipped += clipped.tolist() != u_list
            u[k] = clipped
            if st.x_hat is not None:
                x_hat[k] = np.asarray(st.x_hat, dtype=float).reshape(-1)
            infos.append(st.info)
            f_x[:] = xk
            f_u[:] = clipped
            f_w[:] = W[k]
            if D_u is not None and D_x is not None and f_du is not None and f_dx is not None:
                f_du[:] = D_u[k]
                f_dx[:] = D_x[k]
            F()
            xn = x[k + 1]
            xn[:] = f_next
            # the box is finite, so NaN and inf fail these comparisons too
            if not all(lo <= v <= hi for v, (lo, hi) in zip(xn.tolist(), box, strict=True)):
                tr.status, tr.diverged_at = "diverged", k + 1
                tr.message = (f"state left the plausible box at t = {self.t[k + 1]:g} "
                              f"{plant.time_unit}: x = {xn.tolist()}")
                break
            if progress is not None:
                progress(k + 1, K)
        tr.n_clipped = n_clipped
        return tr

    def _bad_input(self, k: int, u_list: list[float]) -> NmpcbenchError:
        return NmpcbenchError(
            f"{type(self.controller).__name__}.step returned u = {u_list} at step {k}; "
            f"a controller must return {self.plant.nu} finite inputs (fall back to the last "
            "input on solver failure)")

    def _run_meta(self, seed: int, true_plant: Plant | None,
                  disturbances: Sequence[Disturbance]) -> dict[str, Any]:
        """The run's facts beside its plant's description (:attr:`RunResult.meta`)."""
        meta: dict[str, Any] = {"seed": int(seed), **self._meta}
        if true_plant is not None:  # the parameters in which the true plant differs
            meta["true_params"] = {k: v for k, v in true_plant.describe()["params"].items()
                                   if self.plant.params.get(k) != v}
        if disturbances:
            meta["disturbances"] = [d.describe() for d in disturbances]
        if describes(self.controller):
            meta["controller_config"] = described(self.controller)
        return meta

    def _violation(self, episode: _Episode, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The violation of each of the plant's constraints at every sample of the true
        state ``x`` (K+1, n_constraints), with ``u`` (K, s) the inputs applied (the path
        constraints see the input that led to each state; terminal ones only the last sample)."""
        signals = episode.truth.signals
        if signals is None:
            return np.zeros((self.problem.n_steps + 1, 0))
        lo, hi, _ = _constraints.bounds(self.plant.constraints)
        signals.inputs[0][...] = x
        signals.inputs[1][...] = _constraints.inputs_before(u, self.plant.u0,
                                                            self.problem.n_steps + 1)
        signals()
        violation = _constraints.excess(signals.outputs[0], lo, hi)
        _constraints.at_end_only(violation, self.plant.constraints)
        return violation


def simulate(
    plant: Plant,
    controller: Controller,
    seed: int = 0,
    *,
    duration: float | None = None,
    model: DiscreteModel | None = None,
    true_model: DiscreteModel | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Build ``controller`` for ``plant`` and run it once in closed loop (a one-run
    :class:`ClosedLoop`; build one yourself to run many seeds without rebuilding).

    Args:
        plant: the plant (its defaults give x0, u0, bounds, reference, duration).
        controller: any object following the :class:`Controller` protocol.
        seed: fixes the plant noise and the controller's random stream.
        duration: simulated time in the plant's time unit (default ``plant.duration``).
        model: the controller's discrete model (default ``plant.discretize()``).
        true_model: the true plant's discretization (default: the plant's ``true_method``
            and ``true_substeps`` at the same dt; identical to ``model`` unless those differ).
        progress: called as ``progress(k, K)`` after each step.
    """
    loop = ClosedLoop(plant, controller, duration=duration, model=model, true_model=true_model)
    return loop.run(seed, progress=progress)
