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

from typing import Any

import numpy as np

from nmpcbench.core.constraints import violation_metrics
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.steady import SteadyInputs
from nmpcbench.core.steps import aggregate, step_responses

CONVENTIONS = ("sum", "integral")
CRITERIA = ("ISE", "IAE", "ITSE", "ITAE")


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


def evaluate(result: Any, convention: str = "sum", *, steady: SteadyInputs | None = None,
             band: np.ndarray | tuple[float, ...] | float | None = None) -> dict[str, Any]:
    """All metrics of a :class:`~nmpcbench.core.simulate.RunResult` as a flat dict.

    ``steady``: the model's steady-state inputs of the run's set points (for ``effort``; NaN
    without them). ``band``: the success band per controlled state (for the step-response
    quantities; NaN without it). The preview is the plant's (``meta["plant"]["preview"]``).

    A run that did not end ``ok`` (diverged: its state left the plausible box or became
    non-finite, at whichever sample) has every criterion, every RMSE, the effort and the
    smoothness NaN: a partial run's numbers are not comparable with complete ones, and its
    failure is counted by the caller, never hidden (its constraint violations too). Its
    timing is kept.
    """
    plant = result.meta.get("plant", {})
    idx = list(result.meta.get("controlled", []))
    dt = float(result.t[1] - result.t[0])
    scale = np.asarray(result.meta.get("report_scale", [1.0] * result.r.shape[1]))
    if not idx:
        raise ConfigError("evaluate: the run record lacks the controlled-state indices")
    e = (result.r - result.x[:, idx]) * scale
    out: dict[str, Any] = {"status": result.status, "convention": convention}
    chosen = result.meta.get("criteria_columns")  # a variant's `criteria`: some of them
    out.update(criteria(e if chosen is None else e[:, list(chosen)], result.t, dt, convention))
    K = result.n_steps
    err = rmse(result.x[:K], result.x_hat)
    for i, name in enumerate(result.meta.get("state_names", range(len(err)))):
        out[f"rmse_{name}"] = float(err[i])
    K_u = len(result.u)
    out["effort"] = (float("nan") if steady is None else
                     effort_deviation(result.u, steady.along(result.r[:K_u]), dt, convention))
    out["effort_abs"] = effort(result.u, dt, convention)
    if band is None:
        out.update({k: float("nan") for k in ("settling_time", "overshoot_pct", "rise_time")})
    else:
        out.update(aggregate(step_responses(result.t, result.x[:, idx], result.r, band,
                                            int(plant.get("preview", 0) or 0))))
    out["smoothness"] = smoothness(result.u, plant.get("u0", result.u[0]), convention, dt)
    cons = result.meta.get("constraints", [])
    if cons and result.violation is not None:
        out.update(violation_metrics(result.violation, cons, dt, convention))
    if result.status != "ok":
        out.update({k: float("nan") for k in out
                    if k not in ("status", "convention", "steps", "unsettled_steps")})
    out.update(timing(result.step_time))
    out["n_clipped"] = int(result.n_clipped)
    return out
