"""Did a run succeed? Tracking within a band on every set-point plateau, preview allowed.

Each plateau of the reference (from its switch to the next, the last one to the run's end)
is split in three, with ``allowance`` the settling allowance (a fraction of the plateau, the
complement of ``tail``) and ``preview`` the number of samples of the future reference every
controller is shown (the plant's scenario field ``preview``; :class:`~nmpcbench.core.
interfaces.Problem` enforces it):

1. *settling*: the first ``allowance`` of the plateau, not checked;
2. *band*: from there until ``preview`` samples before the next switch, the controlled
   variables must stay within ``band`` of the plateau's set point;
3. *preview*: the last ``preview`` samples before the next switch (none on the last plateau),
   where a controller that sees the next set point may already move towards it: the
   controlled variables must stay in the corridor between the two set points, widened by the
   band on both sides.

With ``preview = 0`` (a plant that declares none) this is the band over the last ``tail`` of
every plateau: the test before preview was allowed, unchanged.

*The controlled variables* are those the run's criteria use: every controlled state, or, when
the plant or the study's variant sets ``criteria = [...]`` (:attr:`~nmpcbench.core.model.
Plant.criteria`), those only; the others are still tracked by the controllers and shown, but
neither the criteria (ISE, ...) nor the band and the corridor test them.

A run *succeeds* when every plateau passes and it never violates a hard constraint of the
plant. Otherwise it is classified by the first matching failure: ``diverged`` (the simulator
stopped it), ``constraint`` (a hard constraint of :mod:`nmpcbench.core.constraints` was
violated at some sample, whatever the tracking), one of the plant's own ``failure_modes``
(e.g. the CSTR's ``quench``; each is tested on the mean state over the last plateau's band
window), or ``off_target`` (settled or wandering outside the band or the corridor).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmpcbench.core.constraints import hard_violated, inputs_before, violation
from nmpcbench.core.errors import ConfigError

_EPS = 1e-9  # time tolerance: t_k = k dt may land a rounding error before a switch


@dataclass(frozen=True)
class FailureMode:
    """A named, plant-specific way of failing, recognised from the mean tail state."""

    name: str
    description: str
    test: Callable[[np.ndarray], bool]


@dataclass(frozen=True)
class PlateauWindows:
    """The samples of one plateau the success test looks at (boolean masks over ``run.t``).

    Attributes:
        value: the plateau's set point (controlled-state units), shape (n_c,).
        next_value: the next plateau's set point, or None on the last plateau.
        band: samples that must lie within the band of ``value``.
        preview: samples that must lie in the corridor between ``value`` and ``next_value``
            widened by the band (all False on the last plateau or with ``preview = 0``).
    """

    value: np.ndarray
    next_value: np.ndarray | None
    band: np.ndarray
    preview: np.ndarray


def preview_of(plant: Any) -> int:
    """The samples of future reference the plant's scenario shows every controller (0 when
    it declares none)."""
    p = getattr(plant, "preview", None)
    return 0 if p is None else int(p)


def windows(t: np.ndarray, plant: Any, tail: float = 0.25,
            preview: int | None = None) -> list[PlateauWindows]:
    """Per plateau: the band and preview windows (module docstring). A sample at a switching
    instant belongs to the new plateau; the last plateau includes the final sample.

    Args:
        t: sample times of the run (plant time unit), equally spaced.
        plant: the plant (its ``reference``; ``preview`` unless given).
        tail: fraction of each plateau, at its end, where the band or the corridor is checked
            (the settling allowance is ``1 - tail``).
        preview: samples of preview (default: the plant's, :func:`preview_of`).
    """
    t = np.asarray(t, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    p = preview_of(plant) if preview is None else int(preview)
    pieces = plant.reference.plateaus(t[-1] + _EPS)
    out = []
    for i, (start, end, value) in enumerate(pieces):
        last = i == len(pieces) - 1
        checked = t >= end - tail * (end - start) - _EPS
        checked &= (t <= end + _EPS) if last else (t < end - _EPS)
        in_preview = np.zeros_like(checked) if last or p == 0 else (
            checked & (t >= end - p * dt - _EPS))
        out.append(PlateauWindows(value, None if last else pieces[i + 1][2],
                                  checked & ~in_preview, in_preview))
    return out


def check_windows(plant: Any, tail: float, preview: int | None = None,
                  duration: float | None = None) -> None:
    """Refuse a preview that leaves some plateau without a band window (ConfigError naming
    ``preview`` and the allowance): the test would then check no set point at all there."""
    dt = plant.dt
    n = int(round((plant.duration if duration is None else duration) / dt))
    t = np.arange(n + 1) * dt
    for i, w in enumerate(windows(t, plant, tail, preview)):
        if not np.any(w.band):
            raise ConfigError(
                f"preview = {preview_of(plant) if preview is None else preview} samples leaves "
                f"plateau {i} of {plant.name} without a band window (settling allowance "
                f"{1 - tail:.0%} of the plateau); shorten the preview or the allowance")


def plateau_errors(run, plant, tail: float = 0.25, preview: int | None = None
                   ) -> list[np.ndarray]:
    """Per plateau: the largest |r - x_c| over its band window, per controlled variable, in the
    state's own unit (NaN where the window holds no sample)."""
    idx = list(plant.reference.indices)
    out = []
    for w in windows(run.t, plant, tail, preview):
        err = np.abs(run.x[w.band][:, idx] - w.value)
        out.append(np.max(err, axis=0) if err.size else np.full(len(idx), np.nan))
    return out


def corridor_excess(run, plant, band: np.ndarray, tail: float = 0.25,
                    preview: int | None = None) -> list[np.ndarray]:
    """Per plateau: how far (state units, >= 0) the controlled variables left the corridor
    between its set point and the next, widened by ``band``, inside its preview window; the
    maximum per controlled variable (0 where there is no preview window)."""
    idx = list(plant.reference.indices)
    out = []
    for w in windows(run.t, plant, tail, preview):
        if w.next_value is None or not np.any(w.preview):
            out.append(np.zeros(len(idx)))
            continue
        lo = np.minimum(w.value, w.next_value) - band
        hi = np.maximum(w.value, w.next_value) + band
        x = run.x[w.preview][:, idx]
        out.append(np.max(np.maximum(lo - x, 0.0) + np.maximum(x - hi, 0.0), axis=0))
    return out


def criteria_columns(plant: Any) -> list[int]:
    """Positions, among the controlled states, of the controlled variables the success test
    checks: the plant's ``criteria_indices`` (module docstring), or all of them."""
    cols = getattr(plant, "criteria_indices", None)
    return list(range(len(plant.reference.indices))) if cols is None else list(cols)


def classify(run: Any, plant: Any, band: Sequence[float] | np.ndarray | float | None = None,
             tail: float = 0.25, preview: int | None = None) -> str:
    """``"success"``, ``"diverged"``, ``"constraint"``, a plant failure mode's name, or
    ``"off_target"``.

    Args:
        run: a :class:`~nmpcbench.core.simulate.RunResult`.
        plant: the plant of the run (its reference, ``success_band``, ``failure_modes`` and
            ``preview``).
        band: allowed |error| per controlled state in the state's unit (default: the plant's
            ``success_band``); only the entries of the states the criteria use
            (:func:`criteria_columns`) are tested.
        tail: fraction of each plateau, at its end, over which the band (and, in the preview
            window, the corridor) must hold; the settling allowance is ``1 - tail``.
        preview: samples of preview allowed before a switch (default: the plant's).
    """
    if run.status != "ok":
        return "diverged"
    if plant.constraints:
        v = run.violation if run.violation is not None else violation(
            plant, run.x, U=inputs_before(run.u, plant.u0, len(run.x)))
        if hard_violated(v, plant.constraints):
            return "constraint"
    band = np.broadcast_to(np.asarray(plant.success_band if band is None else band, float),
                           (len(plant.reference.indices),))
    cols = criteria_columns(plant)
    errs = [e[cols] for e in plateau_errors(run, plant, tail, preview)]
    excess = [e[cols] for e in corridor_excess(run, plant, band, tail, preview)]
    band = band[cols]
    if all(np.all(e <= band) for e in errs) and all(np.all(e <= 0) for e in excess):
        return "success"
    last = windows(run.t, plant, tail, preview)[-1]
    x_mean = np.mean(run.x[last.band], axis=0)
    for mode in plant.failure_modes:
        if mode.test(x_mean):
            return mode.name
    return "off_target"
