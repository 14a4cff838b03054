"""Closed-loop criteria: ISE, IAE, ITSE, ITAE, estimation RMSE, effort, smoothness, timing,
step-response quantities.

Tracking error ``e_k = (r_k - x_c,k) * report_scale`` at the sampling instants t_k = k dt,
k = 0..K (the initial state included), summed over the controlled variables for MIMO plants.

Two conventions (every table says which it used):
- ``sum`` (the paper's Table 5: ISE and IAE carry no time unit, ITSE and ITAE carry one):
  ISE = sum_k e_k^2, IAE = sum_k |e_k|, ITSE = sum_k t_k e_k^2, ITAE = sum_k t_k |e_k|.
- ``integral``: the same sums times dt (rectangle rule of the time integrals).

Effort (input units^2; times dt for ``integral``):
- ``effort`` = sum_k |u_k - u_ss(r_k)|^2, the deviation from the model's steady-state input of
  the set point in force at step k (:class:`nmpcbench.core.steady.SteadyInputs`, solved once
  per set point): what a controller spends beyond holding the set point. NaN when no u_ss is
  given or some set point of the run has none (no steady state within the input bounds
  reaches it; the reason is in ``SteadyInputs.reasons``);
- ``effort_abs`` = sum_k |u_k|^2, the absolute form (the effort before it was a deviation).

Step-response quantities (``settling_time``, ``overshoot_pct``, ``rise_time``, ``steps``,
``unsettled_steps``) are those of :mod:`nmpcbench.core.steps`, judged against the success
band with the plant's preview.

Constraint violations (steps, maximum and integral, per constraint and summed, in the same
convention) are those of :func:`nmpcbench.core.constraints.violation_metrics`.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from nmpcbench.core.constraints import violation_metrics
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.steady import SteadyInputs
from nmpcbench.core.steps import aggregate, step_responses

if TYPE_CHECKING:
    from nmpcbench.core.simulate import RunResult

CONVENTIONS = ("sum", "integral")
CRITERIA = ("ISE", "IAE", "ITSE", "ITAE")
#: per-run step-response quantities (:func:`nmpcbench.core.steps.aggregate`)
STEP_QUANTITIES = ("settling_time", "overshoot_pct", "rise_time")
#: the statistics of a constraint's violation, each the metric :func:`violation_name`
VIOLATION_STATS = ("steps", "max", "integral")
#: the key of the violation statistics over all constraints together
ALL_CONSTRAINTS = "all"


def violation_name(key: str, stat: str) -> str:
    """The metric of violation statistic ``stat`` of constraint ``key``: ``viol_<key>_<stat>``,
    or ``viol_<stat>`` over all constraints (:data:`ALL_CONSTRAINTS`)."""
    return f"viol_{stat}" if key == ALL_CONSTRAINTS else f"viol_{key}_{stat}"


def parse_violation(name: str) -> tuple[str, str] | None:
    """``(key, stat)`` of a :func:`violation_name` (key :data:`ALL_CONSTRAINTS` for the
    total), or None for another metric."""
    if not name.startswith("viol_"):
        return None
    key, _, stat = name[5:].rpartition("_")
    return (key or ALL_CONSTRAINTS, stat) if stat in VIOLATION_STATS else None


def quantities(rmse: Iterable[str], constraints: Iterable[str] = (), *,
               regressed: bool = False) -> list[str]:
    """The quantities a cell has a statistic of, in table order: the criteria,
    ``rmse_<state>`` of each state in ``rmse``, ``effort``, ``effort_abs``, ``smoothness``, the
    step-response quantities and the violation statistics of each constraint key in
    ``constraints`` (:data:`ALL_CONSTRAINTS` for the total). ``regressed``: only those a
    baseline checks (criteria, RMSE, effort, smoothness)."""
    rmse_q = [f"rmse_{nm}" for nm in rmse]
    if regressed:
        return [*CRITERIA, *rmse_q, "effort", "smoothness"]
    return [*CRITERIA, *rmse_q, "effort", "effort_abs", "smoothness", *STEP_QUANTITIES,
            *(violation_name(k, q) for k in constraints for q in VIOLATION_STATS)]


def criteria(e: np.ndarray, t: np.ndarray, dt: float, convention: str = "sum") -> dict[str, float]:
    """ISE, IAE, ITSE, ITAE of errors ``e`` (K+1, n_c) or (K+1,) at times ``t`` (K+1,)."""
    if convention not in CONVENTIONS:
        raise ConfigError(f"metric convention {convention!r} is unknown; use one of {CONVENTIONS}")
    e = np.asarray(e, dtype=float).reshape(len(t), -1)
    t = np.asarray(t, dtype=float)
    sq, ab = np.sum(e**2, axis=1), np.sum(np.abs(e), axis=1)
    scale = 1.0 if convention == "sum" else float(dt)
    return {
        "ISE": float(np.sum(sq) * scale), "IAE": float(np.sum(ab) * scale),
        "ITSE": float(np.sum(t * sq) * scale), "ITAE": float(np.sum(t * ab) * scale),
    }


def rmse(x: np.ndarray, x_hat: np.ndarray) -> np.ndarray:
    """Root mean square of ``x_hat - x`` per column (over rows that are finite in x_hat)."""
    d = np.asarray(x_hat, dtype=float) - np.asarray(x, dtype=float)
    ok = np.isfinite(d)
    count = ok.sum(axis=0)
    total = np.where(ok, d, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(total.sum(axis=0) / np.maximum(count, 1)), np.nan)


def effort(u: np.ndarray, dt: float, convention: str = "sum") -> float:
    """Absolute control effort sum_k |u_k|^2 (times dt for ``integral``), input units^2."""
    return float(np.sum(np.asarray(u) ** 2) * (1.0 if convention == "sum" else dt))


def effort_deviation(u: np.ndarray, u_ss: np.ndarray, dt: float,
                     convention: str = "sum") -> float:
    """Effort relative to the steady state, sum_k |u_k - u_ss,k|^2 (times dt for
    ``integral``), input units^2; ``u_ss`` (K, s) is the steady-state input of the set point at
    each step (NaN anywhere makes the effort NaN)."""
    d = np.asarray(u, dtype=float) - np.asarray(u_ss, dtype=float).reshape(np.shape(u))
    return float(np.sum(d**2) * (1.0 if convention == "sum" else dt))


def smoothness(u: np.ndarray, u0: np.ndarray, convention: str = "sum", dt: float = 1.0) -> float:
    """Input variation sum_k |u_k - u_{k-1}|^2 with u_{-1} = u0 (times dt for ``integral``)."""
    du = np.diff(np.vstack([np.reshape(u0, (1, -1)), u]), axis=0)
    return float(np.sum(du**2) * (1.0 if convention == "sum" else dt))


def timing(step_time: np.ndarray) -> dict[str, float]:
    """Median, 95th percentile and maximum of the per-step compute time, in milliseconds."""
    ms = np.asarray(step_time, dtype=float) * 1e3
    ms = ms[np.isfinite(ms)]
    if ms.size == 0:
        return {"time_median_ms": np.nan, "time_p95_ms": np.nan, "time_max_ms": np.nan}
    return {"time_median_ms": float(np.median(ms)), "time_p95_ms": float(np.percentile(ms, 95)),
            "time_max_ms": float(np.max(ms))}


def evaluate(result: RunResult, convention: str = "sum", *, steady: SteadyInputs | None = None,
             band: np.ndarray | tuple[float, ...] | float | None = None) -> dict[str, Any]:
    """All metrics of a :class:`~nmpcbench.core.simulate.RunResult` as a flat dict.

    The plant's facts come from the run's typed description (``result.plant``, a
    :class:`~nmpcbench.core.plant_info.PlantInfo`): the controlled states, the report scale,
    the state names, u0 (the smoothness' first difference), the preview and the constraints.
    ``steady``: the model's steady-state inputs of the run's set points (for ``effort``; NaN
    without them). ``band``: the success band per controlled state (for the step-response
    quantities; NaN without it). A variant's ``criteria`` (``meta["criteria_columns"]``)
    restricts the criteria and the step-response quantities to those states, as it restricts
    the success test.

    Keys (``convention``: ``sum`` or ``integral``, module docstring): ``status``,
    ``convention``; ``ISE``, ``IAE`` (report unit squared / report unit), ``ITSE``, ``ITAE``
    (the same times the time unit); ``rmse_<state>`` (state unit); ``effort``, ``effort_abs``,
    ``smoothness`` (input units squared); ``settling_time``, ``rise_time`` (time unit),
    ``overshoot_pct`` (%), ``steps``, ``unsettled_steps``; ``viol_steps``, ``viol_max``,
    ``viol_integral`` and ``viol_<key>_<steps|max|integral>`` where the plant has
    constraints; ``time_median_ms``, ``time_p95_ms``, ``time_max_ms``; ``n_clipped``.

    A run that did not end ``ok`` (diverged: its state left the plausible box or became
    non-finite, at whichever sample) has every criterion, every RMSE, the effort and the
    smoothness NaN: a partial run's numbers are not comparable with complete ones, and its
    failure is counted by the caller, never hidden (its constraint violations too). Its
    timing is kept.
    """
    plant = result.plant
    idx = list(plant.controlled)
    dt = float(result.t[1] - result.t[0])
    scale = np.asarray(plant.report_scale)
    if not idx:
        raise ConfigError("evaluate: the run's plant has no controlled-state indices")
    e = (result.r - result.x[:, idx]) * scale
    out: dict[str, Any] = {"status": result.status, "convention": convention}
    chosen = result.meta.get("criteria_columns")  # a variant's `criteria`: some of them
    out.update(criteria(e if chosen is None else e[:, list(chosen)], result.t, dt, convention))
    K = result.n_steps
    err = rmse(result.x[:K], result.x_hat)
    for i, name in enumerate(plant.state_names):
        out[f"rmse_{name}"] = float(err[i])
    K_u = len(result.u)
    out["effort"] = (float("nan") if steady is None else
                     effort_deviation(result.u, steady.along(result.r[:K_u]), dt, convention))
    out["effort_abs"] = effort(result.u, dt, convention)
    if band is None:
        out.update({k: float("nan") for k in STEP_QUANTITIES})
    else:
        cols = list(range(len(idx))) if chosen is None else list(chosen)  # as the criteria
        band_c = np.broadcast_to(np.asarray(band, float), (len(idx),))[cols]
        out.update(aggregate(step_responses(result.t, result.x[:, idx][:, cols],
                                            result.r[:, cols], band_c,
                                            int(plant.preview or 0))))
    out["smoothness"] = smoothness(result.u, np.asarray(plant.u0), convention, dt)
    cons = list(plant.constraints)
    if cons and result.violation is not None:
        out.update(violation_metrics(result.violation, cons, dt, convention))
    if result.status != "ok":
        out.update({k: float("nan") for k in out
                    if k not in ("status", "convention", "steps", "unsettled_steps")})
    out.update(timing(result.step_time))
    out["n_clipped"] = int(result.n_clipped)
    return out
