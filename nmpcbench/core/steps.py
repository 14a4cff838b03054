"""Step-response quantities per set-point step: settling time, overshoot, rise time.

The steps of a run are read from its reference trajectory ``r`` (K+1, n_c) at the samples
t_k: a *switch* is a sample k where some controlled variable's set point changes, from
r_{k-1} to r_k; the *initial approach* is a step at t = 0 from x_c(0) to r_0 for every
controlled variable that starts outside the band (one that starts inside has no initial
step). A controlled variable whose set point does not change at a switch has no step there.

Each step is judged on its *window*: from its instant t_s until ``preview`` samples before
the next switch (the band window's end in :mod:`nmpcbench.core.outcome`), the last one until
the final sample. With e = x - target and s = sign(target - start):

- settling time (plant time unit): from t_s to the instant after which |e| <= band until the
  window ends, the band crossing interpolated linearly between the two samples around it; 0
  when the variable is within the band from t_s on; NaN when it is outside at the window's
  last sample (the step never settled);
- overshoot (% of the step size |target - start|): the largest excursion beyond the target in
  the step's direction, max(s e, 0) / |target - start| * 100 over the window; 0 if none;
- rise time (plant time unit): from the first crossing of 10 % to the first crossing of 90 % of
  the step, fraction = (x - start) / (target - start), crossings interpolated linearly. For a
  switch the search starts ``preview`` samples before it (a controller shown the next set
  point may start rising there); NaN when 90 % is never reached within the window.

Per run (:func:`aggregate`): the maximum over steps and controlled variables of each (NaN for
the settling or rise time as soon as one step has NaN: the run did not settle), the number of
steps and of unsettled steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepResponse:
    """One step of one controlled variable.

    Attributes:
        variable: position of the controlled variable in the reference (0..n_c-1).
        t_step: the step's instant (plant time unit): the switch, or 0 for the initial approach.
        start, target: the value stepped from (the previous set point, or x_c(0)) and the new
            set point, in the state's unit.
        settling_time, rise_time: plant time unit (NaN: never settled / never reached 90 %).
        overshoot_pct: percent of |target - start|.
    """

    variable: int
    t_step: float
    start: float
    target: float
    settling_time: float
    overshoot_pct: float
    rise_time: float


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time ``y`` reaches ``level`` from below, interpolated; NaN if it never does."""
    above = np.flatnonzero(y >= level)
    if above.size == 0:
        return float("nan")
    i = int(above[0])
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    return float(t[i - 1] + (level - y0) / (y1 - y0) * (t[i] - t[i - 1]))


def _settling(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """Instant after which |err| <= band to the end (interpolated), NaN if never."""
    out = np.flatnonzero(np.abs(err) > band)
    if out.size == 0:
        return float(t[0])
    i = int(out[-1])
    if i == len(t) - 1:
        return float("nan")
    a0, a1 = abs(err[i]), abs(err[i + 1])
    return float(t[i] + (a0 - band) / (a0 - a1) * (t[i + 1] - t[i]))


def _one(t, x, k0, k_end, k_rise, start, target, band, j) -> StepResponse:
    """The response of variable ``j`` to a step at sample ``k0`` judged on samples
    ``k0..k_end-1`` (rise searched from ``k_rise``)."""
    size = target - start
    tw, xw = t[k0:k_end], x[k0:k_end]
    ts = _settling(tw, xw - target, band)
    over = float(np.max(np.sign(size) * (xw - target), initial=0.0))
    frac = (x[k_rise:k_end] - start) / size
    tr = t[k_rise:k_end]
    t10, t90 = _crossing(tr, frac, 0.1), _crossing(tr, frac, 0.9)
    return StepResponse(j, float(t[k0]), float(start), float(target), ts - float(t[k0]),
                        max(over, 0.0) / abs(size) * 100.0, t90 - t10)


def step_responses(t: np.ndarray, x_c: np.ndarray, r: np.ndarray,
                   band: np.ndarray | tuple[float, ...] | float,
                   preview: int = 0) -> list[StepResponse]:
    """Every step of a run (module docstring).

    Args:
        t: sample times (K+1,), plant time unit, equally spaced.
        x_c: the controlled variables at the samples, (K+1, n_c), state units.
        r: their set points at the samples, (K+1, n_c).
        band: allowed |error| per controlled variable (state units), scalar or (n_c,).
        preview: samples of preview before a switch (0 when none is declared).
    """
    t = np.asarray(t, float)
    x_c = np.asarray(x_c, float).reshape(len(t), -1)
    r = np.asarray(r, float).reshape(len(t), -1)
    nc = r.shape[1]
    band = np.broadcast_to(np.asarray(band, float), (nc,))
    switches = [k for k in range(1, len(t)) if np.any(r[k] != r[k - 1])]
    edges = [0, *switches, len(t)]
    out = []
    for i, k0 in enumerate(edges[:-1]):
        last = i == len(edges) - 2
        k_end = edges[i + 1] if last else max(edges[i + 1] - preview, k0 + 1)
        for j in range(nc):
            if k0 == 0:
                start = x_c[0, j]
                if abs(start - r[0, j]) <= band[j]:
                    continue
                k_rise = 0
            else:
                start = r[k0 - 1, j]
                if start == r[k0, j]:
                    continue
                k_rise = max(k0 - preview, 0)
            out.append(_one(t, x_c[:, j], k0, k_end, k_rise, start, r[k0, j], band[j], j))
    return out


def aggregate(responses: list[StepResponse]) -> dict[str, float]:
    """Per run: ``settling_time``, ``overshoot_pct``, ``rise_time`` (maxima over the steps;
    NaN without steps, and for the times as soon as one step has NaN), ``steps`` and
    ``unsettled_steps`` (counts)."""
    if not responses:
        nan = float("nan")
        return {"settling_time": nan, "overshoot_pct": nan, "rise_time": nan, "steps": 0,
                "unsettled_steps": 0}
    settle = np.asarray([s.settling_time for s in responses])
    rise = np.asarray([s.rise_time for s in responses])
    return {
        "settling_time": float(np.max(settle)),  # NaN propagates: one unsettled step is enough
        "overshoot_pct": float(max(s.overshoot_pct for s in responses)),
        "rise_time": float(np.max(rise)),
        "steps": len(responses),
        "unsettled_steps": int(np.sum(np.isnan(settle))),
    }
