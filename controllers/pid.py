"""Discrete PID, one loop per controlled variable, with anti-windup and input bounds.

Loop i drives controlled state i (``plant.reference.indices[i]``) with input i, so the plant must
have as many inputs as controlled states. Positional form, at step k with e = r - c:

    P = Kp e
    I = I(k-1) + Ki e dt   (frozen while the output saturates in the error's direction)
    D = Kd d, d = raw first-order filtered with time constant ``tau_d`` (0: unfiltered), raw:
        -dc/dt as a backward difference of c (``derivative = "measurement"``, default: no kick
        at set-point changes), de/dt as a backward difference of e (``"error"``), or minus the
        state that is the derivative of c (``"rate"``: the cart's velocity, the quadrotor's
        rates; taken from the estimate, which follows the measured velocity where it is
        measured)
    u = bias + P + I(k) + D  (``integral = "backward"``, default: the current error included)
     or bias + P + I(k-1) + D  (``"forward"``: the forward rectangle, the integral lags a step)
    u clipped to the bounds,

with dt in the plant's time unit and ``bias = u0`` (bumpless start from the pre-run input).
``nmpcbench.controllers.pid_design`` linearizes this closed loop for any form.

What the PID feeds back: the controlled state from an estimator chosen by name (default
``auto``: the true state where the plant measures the full state without noise, an EKF
otherwise; :mod:`nmpcbench.plugins.estimating`). On the CSTR the controlled concentration
is not measured, so the PID acts on the EKF's estimate of C computed from the measured
temperature.

Gains (``gains``; explicit ``kp``/``ki``/``kd`` override any of them, ``gain_scale`` then
multiplies each loop's gains):

- ``"auto"`` (default): ``"tuned"`` on the paper's problems, ``"rule"`` on every other plant;
- ``"tuned"``: our gains tuned for minimum ISE, like the paper tuned its own
  (``controllers/data/pid_tuned.csv`` says how and on which seeds);
- ``"rule"``: pole placement on the linearization (``nmpcbench.controllers.pid_design``),
  checked for stability on the linearized discrete closed loop of the configured form;
- ``"paper"``: Table 4 as printed, in the plant's units (N per m on the cart, N m per rad on
  the quadrotor);
- ``"paper_scaled"``: Table 4 read as commands of the controlled state's second derivative
  (rad/s^2 per rad), i.e. each loop's gains multiplied by its inertia: divided by
  ``d(dx_rate/dt)/du_i`` (the quadrotor's Ixx, Iyy, Izz; the cart's mass, 1 kg, changes
  nothing). Defined where each controlled state's derivative is a state.

The paper does not give its discrete form, and stability depends on it. On the cart at
dt = 0.4 s, Table 4's gains give a linearized closed loop with spectral radius 1.94 in the
default form (backward-difference derivative, backward integral) but 0.91 with
``derivative = "rate", integral = "forward"`` (``tests/test_pid_forms.py``); the quadrotor's
Table 4 gains are unstable as N m per rad (3.8) and stable scaled by the inertias (0.98, any
form). The paper's PID rows are therefore ``gains = "paper", derivative = "rate", integral =
"forward"`` on the cart and ``gains = "paper_scaled"`` with the same form on the quadrotor.
On the CSTR Table 4 works in the default form and scores far better than the paper's PID row,
so the paper's PID setup differed in ways it does not state.

Constraints: a PID does not see the plant's state and output constraints
(:mod:`nmpcbench.core.constraints`); it respects only the input bounds (clipping, anti-windup).
Their violations are measured like every controller's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from nmpcbench.controllers.linearization import design_point
from nmpcbench.controllers.paper import has_paper_row, paper_parameters, tuned_pid_gains
from nmpcbench.controllers.pid_design import (
    closed_loop_matrix,
    input_gains_on_rates,
    rate_states,
    rule_gains,
    spectral_radius,
)
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem, Step
from nmpcbench.plugins.estimating import Estimating
from nmpcbench.plugins.space import DeclaredSpace
from nmpcbench.plugins.validation import check_choices, finite, nonnegative
from nmpcbench.plugins.weights import per_component

GAINS = ("auto", "tuned", "rule", "paper", "paper_scaled")


class PID:
    """Discrete multi-loop PID with anti-windup (see module docstring)."""

    summary = "discrete PID per channel, anti-windup; tuned, rule-based or Table 4 gains"
    #: default search space of ``tune = "default"`` and ``nmpcbench tune pid`` (log-scaled;
    #: gains in the plant's units: the CSTR's tuned kp is 1.6e3 (l/min)/(mol/l), so the box
    #: reaches 1e4 to hold the gains the project ships)
    tune_space: ClassVar[DeclaredSpace] = {"kp": (1e-3, 1e4), "ki": (1e-3, 1e4),
                                           "kd": (1e-3, 1e3)}

    @dataclass(frozen=True)
    class Config:
        """Gains in input units per controlled-variable unit (Ki per time unit, Kd times time
        unit); None takes the value of the ``gains`` source for the plant."""

        kp: float | tuple[float, ...] | None = None
        ki: float | tuple[float, ...] | None = None
        kd: float | tuple[float, ...] | None = None
        gains: Literal["auto", "tuned", "rule", "paper", "paper_scaled"] = "auto"
        derivative: Literal["measurement", "error", "rate"] = "measurement"
        integral: Literal["backward", "forward"] = "backward"
        anti_windup: Literal["clamp", "none"] = "clamp"
        tau_d: float = 0.0
        gain_scale: float | tuple[float, ...] = 1.0
        estimator: str = "auto"
        estimator_params: dict = field(default_factory=dict)

        def __post_init__(self) -> None:
            for key in ("kp", "ki", "kd"):
                finite("pid", key, getattr(self, key), "give the gain in input units per "
                       "controlled-variable unit (a number or one per loop), or leave it out "
                       "for the gains source")
            finite("pid", "gain_scale", self.gain_scale, "give a factor per loop (1 = none)")
            nonnegative("pid", "tau_d", self.tau_d, "give the derivative filter's time "
                        "constant in the plant's time unit (0 = unfiltered)")
            check_choices(self, "pid")

    def __init__(self, config: Config | None = None) -> None:
        self.config = c = config or self.Config()
        self.estimating = Estimating("pid", c.estimator, c.estimator_params)
        self.needs_true_state = False
        self.gains_used: str | None = None
        self.rule_details: list[dict] = []  # per loop: the rule's rate, limited or not

    def describe(self) -> dict[str, Any]:
        out = asdict(self.config)
        out.update(kp=self.kp.tolist(), ki=self.ki.tolist(), kd=self.kd.tolist(),
                   gains_used=self.gains_used, rule=self.rule_details,
                   **self.estimating.describe())
        return out

    def _table_gains(self, problem: Problem) -> dict[str, np.ndarray]:
        """Kp, Ki, Kd per loop from the ``gains`` source (only called if one is missing)."""
        plant, c = problem.plant, self.config
        source = c.gains
        if source == "auto":
            source = "tuned" if has_paper_row(plant.problem_id) else "rule"
        self.gains_used = source
        if source == "rule":
            self.rule_details = []
            kp, ki, kd = rule_gains(plant, problem.dt, self.rule_details)
            return {"kp": kp, "ki": ki, "kd": kd}
        try:
            row = (tuned_pid_gains if source == "tuned" else paper_parameters)(plant.problem_id)
        except ConfigError:
            raise ConfigError(
                f"pid: gains = {c.gains!r} has no row for plant {plant.name} (problem_id "
                f"{plant.problem_id!r}); set kp, ki and kd in the controller's parameters, or "
                "use gains = 'rule'"
            ) from None
        scale = 1.0 / input_gains_on_rates(plant) if source == "paper_scaled" else 1.0
        return {k: np.full(plant.nu, row[k.capitalize()]) * scale for k in ("kp", "ki", "kd")}

    def build(self, problem: Problem) -> None:
        plant, c = problem.plant, self.config
        s = problem.model.nu
        if len(problem.controlled) != s:
            raise ConfigError(
                f"pid: plant {plant.name} has {s} inputs but {len(problem.controlled)} "
                "controlled states; a multi-loop PID pairs them one to one"
            )
        self.gains_used = "explicit"
        table = self._table_gains(problem) if None in (c.kp, c.ki, c.kd) else {}
        scale = per_component(c.gain_scale, s, "pid: gain_scale", nonnegative=False)
        self.kp, self.ki, self.kd = (
            per_component(table[k] if getattr(c, k) is None else getattr(c, k), s, f"pid: {k}",
                          nonnegative=False) * scale
            for k in ("kp", "ki", "kd")
        )
        self.rates = rate_states(plant) if c.derivative == "rate" else None
        if self.gains_used == "rule":
            self._check_rule(problem)
        self.estimating.build(problem)
        self.needs_true_state = self.estimating.needs_true_state
        self.problem, self.dt = problem, problem.dt
        self.idx = np.asarray(problem.controlled)
        self.u_min, self.u_max = plant.u_min, plant.u_max
        self.bias = plant.u0.copy()

    def _check_rule(self, problem: Problem) -> None:
        """The rule's gains must stabilize the linearized discrete closed loop."""
        c, plant = self.config, problem.plant
        M = closed_loop_matrix(problem.model, *design_point(plant), self.kp, self.ki, self.kd,
                               derivative=c.derivative, integral=c.integral, tau_d=c.tau_d,
                               rates=self.rates)
        radius = spectral_radius(M)
        if not radius < 1:
            raise ConfigError(
                f"pid: the gains of the pole-placement rule (kp {self.kp.tolist()}, ki "
                f"{self.ki.tolist()}, kd {self.kd.tolist()}) do not stabilize the linearized "
                f"closed loop of plant {plant.name} (spectral radius {radius:.3g}); set kp, ki "
                "and kd in the controller's parameters")

    def reset(self, rng: np.random.Generator) -> None:
        self.estimating.reset(rng)
        s = self.bias.size
        self.u_prev = self.bias.copy()
        self.integral = np.zeros(s)
        self.d_state = np.zeros(s)
        self.prev_c: np.ndarray | None = None
        self.prev_e: np.ndarray | None = None

    def step(self, k: int, y: np.ndarray) -> Step:
        c, dt = self.config, self.dt
        x_hat = self.estimating.update(k, y, self.u_prev)
        cv = x_hat[self.idx]
        e = self.problem.reference_window(k, 1)[0] - cv
        if c.derivative == "measurement":
            raw = -(cv - (cv if self.prev_c is None else self.prev_c)) / dt
        elif c.derivative == "error":
            raw = (e - (e if self.prev_e is None else self.prev_e)) / dt
        else:
            raw = -x_hat[self.rates]
        self.d_state = raw if c.tau_d == 0 else self.d_state + dt / (c.tau_d + dt) * (
            raw - self.d_state)
        integral = self.integral + self.ki * e * dt
        used = integral if c.integral == "backward" else self.integral
        u_free = self.bias + self.kp * e + used + self.kd * self.d_state
        u = np.clip(u_free, self.u_min, self.u_max)
        if c.anti_windup == "clamp":
            # conditional integration: keep the old integral where the output saturates and
            # the error pushes it further into saturation
            winding = (u != u_free) & (np.sign(e * self.ki) == np.sign(u_free - u))
            integral = np.where(winding, self.integral, integral)
        self.integral, self.prev_c, self.prev_e, self.u_prev = integral, cv, e, u
        return Step(u=u, x_hat=x_hat, info={"saturated": bool(np.any(u != u_free))})
