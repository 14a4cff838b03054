"""CACC parameters: the user's Config, the same resolved for one plant (Settings, a Config
with every field filled), the named variants, Table 2 defaults.

Every field left at ``None`` is filled in :func:`resolve`, one named step per concern: the
estimator and the mode, the Table 2 values of the paper for the plant's ``problem_id``
(``nmpcbench.controllers.paper.paper_parameters``) on the paper's problems and values derived
from the plant on every other plant (:mod:`nmpcbench.controllers.cacc.defaults`), then the
preset of the chosen ``variant`` for the algorithmic options, then the values derived from the
others (T_c, w_con, N_t), each checked. Explicit values always win, so a sensitivity study (the
paper's Fig. 5: w_TE, w_CE, w_CS, T_p, sigma_v, N_t) is a config change only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

import numpy as np

from nmpcbench.compute.codegen import EvalPath
from nmpcbench.compute.limits import check_horizon, rollout_bytes_per_instruction
from nmpcbench.controllers.cacc.defaults import (
    PLANT_T_C,
    colony_estimator,
    control_horizon,
    derivation_note,
    plant_parameters,
    prediction_noise,
)
from nmpcbench.controllers.paper import has_paper_row, paper_parameters
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.interfaces import Problem
from nmpcbench.core.model import Plant
from nmpcbench.core.simulate import make_problem
from nmpcbench.plugins.validation import check_choices, integer, nonnegative, positive
from nmpcbench.plugins.weights import per_component

#: the algorithmic options of each variant (see the package docstring for their meaning)
VARIANTS: dict[str, dict[str, object]] = {
    # the paper read literally: uniform initial colony (states and controls), controls
    # propagated by eq. 7 element by element from u(k-1) = u_hat(k-1), the best point found
    # anew at every time step, process noise in every prediction (eqs. 9 and 11)
    "paper": {"state_init": "uniform", "control_init": "uniform",
              "control_propagation": "eq7", "carry_best": False, "prediction_noise": True,
              "output": "top_mean", "w_prior": 0.0, "coupling": "joint",
              "sigma_floor": 0.0, "T_c": "full"},
    # the smallest departure from "paper" that the text supports: the controls start as a
    # random walk from u(-1) = u0 (eq. 10 applied at k = 0 instead of uniform draws), and
    # eq. 10 propagates them as a chain from u_hat(k-1) at every step (the walk reading of
    # eqs. 7 and 10, see the package docstring); everything else as "paper"
    "minimal": {"state_init": "uniform", "control_init": "walk",
                "control_propagation": "walk", "carry_best": False, "prediction_noise": True,
                "output": "top_mean", "w_prior": 0.0, "coupling": "joint",
                "sigma_floor": 0.0, "T_c": "full"},
    # documented robust variant: controls start as a random walk from u(-1) (eq. 10 at
    # k = 0), the previous plan is shifted one step (warm start), the best point is carried
    # over (elitism), the states start around the plant's initial estimate, and an arrival
    # cost keeps each ant's state near the prediction of the previous estimate; the state
    # part is ranked by the estimation terms alone, then the controls from that estimate
    # (sigma_floor > 0, a roughening of the pheromone, was tried and made the CSTR worse)
    "robust": {"state_init": "prior", "control_init": "walk",
               "control_propagation": "shift", "carry_best": True, "prediction_noise": False,
               "output": "top_mean", "w_prior": 1.0, "coupling": "sequential",
               "sigma_floor": 0.0, "T_c": "full"},
    # "robust" with a control horizon: the ants search the first T_c inputs and the
    # prediction holds the last of them (T_c = "auto": at most CONTROL_DIMS searched inputs,
    # defaults.control_horizon). With every input free, the last inputs of the horizon reach
    # no (or one) tracked sample on a plant of relative degree 2, only the weak effort and
    # smoothness terms rank them, and the shift carries them into the plan unranked
    "robust_blocked": {"state_init": "prior", "control_init": "walk",
                       "control_propagation": "shift", "carry_best": True,
                       "prediction_noise": False, "output": "top_mean", "w_prior": 1.0,
                       "coupling": "sequential", "sigma_floor": 0.0, "T_c": "auto"},
}
#: default weight of the constraint term per variant: none in the paper (it has no
#: constraints); in the robust variant None = w_TE + w_CE + w_CS, so that the worst violating
#: ant of an iteration pays as much as the worst ant on every other control term together
W_CON: dict[str, float | None] = {"paper": 0.0, "minimal": 0.0, "robust": None,
                                 "robust_blocked": None}
INNER_LOOPS = ("numpy", "fused")
TABLE2 = ("w_EE", "w_TE", "w_CE", "w_CS", "T_p", "sigma_v", "N", "l_max")


@dataclass(frozen=True)
class Config:
    """CACC configuration. ``None`` = Table 2 value (weights, T_p, sigma_v, N, l_max; derived
    from the plant where Table 2 has no row) or the variant's preset (algorithmic options).

    Attributes:
        variant: ``"paper"`` (faithful, reproducible), ``"minimal"`` (the paper with the
            controls as a random walk from u(k-1)), ``"robust"`` or ``"robust_blocked"``
            (robust with a control horizon; see VARIANTS).
        w_EE, w_TE, w_CE, w_CS: weights of estimation, tracking, effort, smoothness (eq. 13).
        w_con: weight of the constraint term, normalized by the worst ant like the others (not
            in the paper): the violation of the plant's constraints by each ant's prediction,
            each in its constraint's scale (``nmpcbench.core.constraints``). Default per
            variant (``W_CON``): 0 in ``paper`` and ``minimal`` (the paper has no constraint
            term), w_TE + w_CE + w_CS in ``robust`` and ``robust_blocked``.
        T_p: prediction horizon, steps (where the plant has no Table 2 row, a derived N and
            sigma_v follow the T_p that runs). sigma_v: std of the control random walk (eq. 7),
            in input units (a number, or one per input). N: ants. l_max: inner iterations per
            time step.
        T_c: control horizon, steps (1..T_p; not in the paper): the ants carry the first T_c
            inputs of the horizon, and the prediction holds the last of them for the remaining
            T_p - T_c steps (move blocking). ``"full"`` = T_p, every input of the horizon free
            (the paper's eq. 6); ``"auto"``: the largest T_c <= T_p with at most
            ``defaults.CONTROL_DIMS`` searched inputs (``defaults.control_horizon``). Left
            out: the variant's preset on the paper's problems, ``defaults.PLANT_T_C``
            (``"auto"``) for every variant on any other plant.
        N_t: top ants averaged in eq. 19 (not in the paper; default round(N / 5), >= 1).
        mode: ``"joint"`` (estimate x and u), ``"control_only"`` (the state is given: the
            simulator passes x, or ``estimator`` estimates it; the augmented state is the
            controls alone, w_EE unused) or ``"auto"`` (control_only when
            ``plant.full_state`` or with an ``estimator``).
        estimator: None (default): ``"colony"`` on the paper's problems and with mode =
            ``"joint"``, elsewhere ``"colony"`` where its one-sample innovation sees every
            state and ``"ekf"`` where it does not (``defaults.colony_estimator``; the reason
            is recorded as ``estimator_choice``); ``"colony"`` (the ants estimate the
            state, the paper) or the name of a registered estimator (``"ekf"``, ``"ukf"``,
            ``"pf"``, ``"true"``, ``"auto"``) whose estimate the colony's controls predict
            from (control-only mode; not in the paper: it separates what the colony's
            estimate costs from what its control search does). ``estimator_params``: that
            estimator's parameters.
        stabilizer: add ``plant.stabilizer(x_hat, u_prev)`` to the ants' controls (``"auto"``:
            when the plant has one; ``"on"`` requires it; ``"off"`` never).
        bounds: how sampled ants are kept in the box: ``"reflect"`` (mirror at the bound),
            ``"clip"`` (onto the bound) or ``"resample"`` (out-of-box components redrawn
            uniformly in the box).
        preview: the tracking reference over the horizon is the future schedule x_d(k+i)
            (True) or the current set point held (False).
        state_init: initial states of the ants: ``"uniform"`` in the plausible box (paper) or
            ``"prior"`` (Gaussian around the plant's x_hat0 with covariance P0, kept in box).
        init_box: the box of the uniform initial states (``state_init = "uniform"``): None
            (default) the plant's plausible box, the paper's "augmented state space" read
            literally; a number k: x_hat0 +- k sqrt(diag P0), inside the plausible box (the
            paper gives no box: on the CSTR the plausible box spans C in [0, 1] mol/l, so most
            initial ants start far from any sensible concentration).
        control_init: initial control sequences: ``"uniform"`` in the input bounds (paper) or
            ``"walk"`` (eq. 10 from u(-1) = u0).
        control_propagation: from one time step to the next: ``"eq7"`` (element i of the new
            sequence = element i of the old plus v, element 0 re-anchored at u_hat(k-1)),
            ``"walk"`` (eq. 10 as a chain from u_hat(k-1)) or ``"shift"`` (the old plan shifted
            one step, last element repeated, plus v).
        carry_best: the best point of the previous step replaces the worst ant before
            propagation (elitism).
        prediction_noise: sample process noise in each ant's prediction (eqs. 9, 11).
        output: ``"top_mean"`` (eq. 19) or ``"best"`` (the best point found in the step).
        w_prior: weight of the arrival-cost term ``(x - F(x_hat(k-1), u(k-1)))' P0^-1 (...)``
            (normalized like the others; 0 = off, the paper).
        coupling: ``"joint"`` (eq. 13: one cost ranks the whole augmented state, the paper) or
            ``"sequential"`` (first the state block is searched with the estimation terms
            alone, then the control block with the tracking, effort and smoothness terms,
            every ant predicting from that estimate).
        sigma_floor: lower bound of the pheromone width (eq. 18): ``sigma_floor * sqrt(P0_dd)``
            on each state dimension and ``sigma_v`` on the controls when > 0 (0 = none, the
            paper; without it the colony collapses within a few steps at the paper's tiny
            process noise and the estimate then runs open loop).
        eval_path: ``"auto"`` (gcc-compiled when available, default), ``"compiled"``,
            ``"interpreted"``.
        inner_loop: ``"numpy"`` (the reference: a Python loop over the iterations, numpy on
            whole arrays around one rollout call each) or ``"fused"`` (all iterations of a
            time step in one compiled CasADi Function, ``nmpcbench.controllers.cacc.fused``; same
            random numbers, same results up to rounding).
    """

    variant: Literal["paper", "minimal", "robust", "robust_blocked"] = "paper"
    w_EE: float | None = None
    w_TE: float | None = None
    w_CE: float | None = None
    w_CS: float | None = None
    w_con: float | None = None
    T_p: int | None = None
    T_c: int | Literal["full", "auto"] | None = None
    sigma_v: float | tuple[float, ...] | None = None
    N: int | None = None
    l_max: int | None = None
    N_t: int | None = None
    mode: Literal["auto", "joint", "control_only"] = "auto"
    estimator: str | None = None
    estimator_params: dict[str, Any] = field(default_factory=dict)
    stabilizer: Literal["auto", "on", "off"] = "auto"
    bounds: Literal["reflect", "clip", "resample"] = "reflect"
    preview: bool = True
    state_init: Literal["uniform", "prior"] | None = None
    init_box: float | None = None
    control_init: Literal["uniform", "walk"] | None = None
    control_propagation: Literal["eq7", "walk", "shift"] | None = None
    carry_best: bool | None = None
    prediction_noise: bool | None = None
    output: Literal["top_mean", "best"] | None = None
    w_prior: float | None = None
    coupling: Literal["joint", "sequential"] | None = None
    sigma_floor: float | None = None
    eval_path: EvalPath = "auto"
    inner_loop: Literal["numpy", "fused"] = "fused"
    objective: str | dict | None = None  # only the tracking cost (refused otherwise)

    def __post_init__(self) -> None:
        if self.objective not in (None, "tracking"):
            raise ConfigError(f"cacc: objective = {self.objective!r} is not supported: CACC "
                              "divides each cost term by the worst ant's (eqs. 13-17), which "
                              "needs a cost >= 0; use nmpc, mppi or pfmpc for this objective")
        for key, what in (("w_EE", "estimation"), ("w_TE", "tracking"), ("w_CE", "effort"),
                          ("w_CS", "smoothness"), ("w_prior", "arrival-cost"),
                          ("w_con", "constraint")):
            nonnegative("cacc", key, getattr(self, key), f"give the {what} weight of eq. 13, "
                        "or leave it out for the default (Table 2, the plant's or the variant's)")
        integer("cacc", "T_p", self.T_p, "give the prediction horizon in steps, or leave it "
                "out for the default")
        if self.T_c not in ("full", "auto"):  # a string besides these fails as a non-integer
            integer("cacc", "T_c", self.T_c, "give the control horizon in steps (1..T_p), "
                    "'full' (T_p) or 'auto', or leave it out for the variant's")
        integer("cacc", "N", self.N, "give the number of ants, or leave it out for the default")
        integer("cacc", "l_max", self.l_max, "give the inner iterations per time step, or "
                "leave it out for the default")
        integer("cacc", "N_t", self.N_t, "give the number of top ants averaged in eq. 19 "
                "(1..N), or leave it out for round(N / 5)")
        nonnegative("cacc", "sigma_v", self.sigma_v, "give the control random walk's std in "
                    "input units, or leave it out for the default")
        nonnegative("cacc", "sigma_floor", self.sigma_floor, "give the pheromone width's "
                    "floor in prior standard deviations (0 = none)")
        if self.init_box is not None:
            positive("cacc", "init_box", self.init_box, "give the initial box's half-width in "
                     "prior standard deviations, or leave it out for the plausible box")
        check_choices(self, "cacc")


@dataclass(frozen=True)
class Settings(Config):
    """A :class:`Config` with every field resolved for one plant by :func:`resolve` (run
    metadata records it: :meth:`record`): no ``None`` left, ``mode`` is ``"joint"`` or
    ``"control_only"``, ``T_c`` an integer in 1..T_p.

    Attributes (beyond Config's):
        stabilizer: whether ``plant.stabilizer`` is added to the ants' controls.
        estimator_choice: why ``estimator`` is what it is (``"given"`` when the user named it).
        defaults_source: where the Table 2 values left out come from: the paper's row, or the
            plant (``defaults.derivation_note``); ``"given"`` when none was left out.
    """

    stabilizer: bool = False  # type: ignore[assignment]  # resolved from "auto"/"on"/"off"
    estimator_choice: str = ""
    defaults_source: str = ""

    def record(self) -> dict[str, Any]:
        """The resolved values as run metadata records them (the objective is always the
        tracking cost of eq. 13, so it is not among them)."""
        out = asdict(self)
        del out["objective"]
        return out


def resolve(config: Config, plant: Plant, dt: float | None = None,
            problem: Problem | None = None) -> Settings:
    """Fill the ``None`` fields of ``config`` for ``plant`` (sampled every ``dt``, default the
    plant's) and check the values: a given T_p first, against the build budget of ``problem``
    (the problem the colony is built for; default the plant's own, sampled every ``dt``),
    then Table 2 on the paper's problems, the rules of
    :mod:`nmpcbench.controllers.cacc.defaults` on every other plant, the variant's presets
    and the values derived from the others."""
    dt = plant.dt if dt is None else dt
    _check_given_horizon(config, plant, dt, problem)
    values = {f.name: getattr(config, f.name) for f in fields(config)}
    values["estimator"], values["estimator_choice"] = _estimator(config, plant, dt)
    values["mode"] = _mode(config, values["estimator"], plant)
    values["defaults_source"] = _defaults_source(values, plant, dt)
    values.update(_table2(values, plant, dt))
    values.update(_plant_presets(values, config.variant, plant, dt))
    values.update({k: v for k, v in VARIANTS[config.variant].items() if values[k] is None})
    values.update(_horizons(values, plant))
    values["w_con"] = _w_con(values, config.variant)
    values["N_t"] = _top_ants(values)
    values.update(_weights(values))
    values["sigma_v"] = _sigma_v(values["sigma_v"], plant)
    _check_inner_loop(values["inner_loop"])
    values["stabilizer"] = _stabilizer(values["stabilizer"], plant)
    return Settings(**values)


def _check_given_horizon(config: Config, plant: Plant, dt: float,
                         problem: Problem | None) -> None:
    """Refuse a given T_p (an integer >= 1: :class:`Config` checks that) whose colony could not
    be built within the build budget (:func:`nmpcbench.compute.limits.check_horizon`, the
    rollout alone: the colony's buffers only add to it), before anything is derived from it:
    the walk, the colony and the prediction noise each loop over the horizon."""
    if config.T_p is None:
        return
    if problem is None:
        problem = make_problem(plant, model=plant.discretize(dt))
    check_horizon("cacc", "T_p", int(config.T_p), problem,
                  bytes_per_instruction=rollout_bytes_per_instruction(config.eval_path),
                  what="its colony's rollout")


def _estimator(config: Config, plant: Plant, dt: float) -> tuple[str, str]:
    """(estimator, why): the user's, the colony on the paper's problems and in joint mode,
    else the colony where it sees every state (``defaults.colony_estimator``)."""
    if config.estimator is not None:
        return config.estimator, "given"
    if has_paper_row(plant.problem_id):
        return "colony", "the paper's problem"
    if config.mode == "joint":
        return "colony", "mode = 'joint'"
    return colony_estimator(plant, dt)


def _mode(config: Config, estimator: str, plant: Plant) -> str:
    """``"joint"`` or ``"control_only"``: a named estimator leaves the colony the controls."""
    external = estimator != "colony"
    if external and config.mode == "joint":
        raise ConfigError(f"cacc: estimator = {estimator!r} estimates the state, so "
                          "the colony searches the controls only; use mode = 'auto' or "
                          "'control_only' (or estimator = 'colony' for the joint search)")
    if config.estimator_params and not external:
        raise ConfigError("cacc: estimator_params given with estimator = 'colony'; name the "
                          "estimator they are for (e.g. estimator = 'pf')")
    if config.mode == "auto":
        return "control_only" if plant.full_state or external else "joint"
    return config.mode


def _defaults_source(values: dict[str, Any], plant: Plant, dt: float) -> str:
    """Where the Table 2 values left out come from (``Settings.defaults_source``)."""
    if all(values[k] is not None for k in TABLE2):
        return "given"
    if has_paper_row(plant.problem_id):
        return "Table 2 (the paper's problem)"
    derived = [k for k in TABLE2 if values[k] is None]
    return derivation_note(plant, dt, derived + ["T_c"] * (values["T_c"] is None),
                           T_p=values["T_p"])


def _plant_presets(values: dict[str, Any], variant: str, plant: Plant, dt: float
                   ) -> dict[str, Any]:
    """On a plant without a Table 2 row, the algorithmic options derived from the plant
    (``defaults``): the control horizon of every variant, and whether a variant that samples
    the process noise in its predictions keeps it; the paper's problems keep the presets."""
    if has_paper_row(plant.problem_id):
        return {}
    out: dict[str, Any] = {}
    if values["T_c"] is None:
        out["T_c"] = PLANT_T_C
    if values["prediction_noise"] is None and VARIANTS[variant]["prediction_noise"]:
        out["prediction_noise"], why = prediction_noise(plant, dt, int(values["T_p"]))
        out["defaults_source"] = f"{values['defaults_source']}; {why}"
    return out


def _table2(values: dict[str, Any], plant: Plant, dt: float) -> dict[str, Any]:
    """The Table 2 parameters left out: the paper's row, or derived from the plant."""
    missing = [k for k in TABLE2 if values[k] is None]
    if not missing:
        return {}
    if has_paper_row(plant.problem_id):
        row = paper_parameters(plant.problem_id)
    else:
        row = plant_parameters(plant, dt, estimate=values["mode"] == "joint",
                               T_p=values["T_p"])
    return {k: row[k] for k in missing}


def _horizons(values: dict[str, Any], plant: Plant) -> dict[str, int]:
    """T_p, N and l_max as integers >= 1, and T_c as an integer in 1..T_p."""
    out = {}
    for k in ("T_p", "N", "l_max"):
        if float(values[k]) != int(values[k]) or int(values[k]) < 1:
            raise ConfigError(f"cacc: {k} = {values[k]} must be an integer >= 1")
        out[k] = int(values[k])
    T_c = values["T_c"]
    if T_c == "full":
        T_c = out["T_p"]
    elif T_c == "auto":
        T_c = control_horizon(out["T_p"], plant.nu)
    if float(T_c) != int(T_c) or not 1 <= int(T_c) <= out["T_p"]:
        raise ConfigError(f"cacc: T_c = {T_c} must be an integer in 1..T_p = {out['T_p']}")
    out["T_c"] = int(T_c)
    return out


def _w_con(values: dict[str, Any], variant: str) -> float:
    """The constraint weight: given, or the variant's (``W_CON``; None = w_TE + w_CE + w_CS)."""
    if values["w_con"] is not None:
        return values["w_con"]
    preset = W_CON[variant]
    return values["w_TE"] + values["w_CE"] + values["w_CS"] if preset is None else preset


def _top_ants(values: dict[str, Any]) -> int:
    """N_t: given, or round(N / 5) and at least 1; in 1..N."""
    N_t = max(1, round(values["N"] / 5)) if values["N_t"] is None else values["N_t"]
    if not 1 <= N_t <= values["N"]:
        raise ConfigError(f"cacc: N_t = {N_t} must lie in 1..N = {values['N']}")
    return N_t


def _weights(values: dict[str, Any]) -> dict[str, float]:
    """The weights and the pheromone floor as floats >= 0."""
    out = {}
    for k in ("w_EE", "w_TE", "w_CE", "w_CS", "w_con", "w_prior", "sigma_floor"):
        out[k] = float(values[k])
        if out[k] < 0:
            raise ConfigError(f"cacc: {k} = {out[k]} must be >= 0")
    return out


def _sigma_v(value: float | tuple[float, ...], plant: Plant) -> float | tuple[float, ...]:
    """sigma_v as a float (one for every input) or one float per input."""
    per_input = per_component(value, plant.nu, "cacc: sigma_v")
    return float(per_input[0]) if np.ndim(value) == 0 else tuple(float(v) for v in per_input)


def _check_inner_loop(inner_loop: str) -> None:
    if inner_loop not in INNER_LOOPS:
        raise ConfigError(f"cacc: inner_loop = {inner_loop!r}; use one of {INNER_LOOPS}")


def _stabilizer(choice: str, plant: Plant) -> bool:
    """Whether the plant's stabilizer is added: ``"auto"`` where it has one."""
    if choice == "on" and plant.stabilizer is None:
        raise ConfigError(f"cacc: stabilizer = 'on' but plant {plant.name} ({plant.case}) has "
                          "no stabilizer; use 'auto' or 'off'")
    return choice != "off" and plant.stabilizer is not None
