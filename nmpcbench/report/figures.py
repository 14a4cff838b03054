"""Figures with matplotlib (written headless, PNG and/or PDF by the file suffix).

The panels every trajectory figure is made of, one style for all of them:

- :func:`draw_state`: one state over time: true (solid), estimated (dash-dot), measured
  (dots), set point (dashed, drawn as a step);
- :func:`draw_inputs`: inputs held over each sample (zero-order hold, drawn as stairs) with
  their bounds (dotted);
- :func:`display`: the unit a signal is drawn in (angles in degrees, as the paper's figures).

:func:`plot_run` stacks them for one run (every state, then every input); the study figures
(:mod:`.study_figures`) and the paper's figures (:mod:`.paper_figures`) lay out the same
panels differently.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from nmpcbench.core.model import Plant, Signal, measured_states

#: data unit -> (unit drawn, factor): radians are drawn in degrees, as in the paper's figures
DISPLAY_UNITS = {"rad": ("deg", 180 / math.pi), "rad/s": ("deg/s", 180 / math.pi)}

ArrayLike = Sequence[float] | np.ndarray


def display(signal: Signal) -> tuple[str, float]:
    """(unit, factor): the unit ``signal`` is drawn in and the factor from its data unit."""
    return DISPLAY_UNITS.get(signal.unit, (signal.unit, 1.0))


def axis_label(signals: Sequence[Signal]) -> str:
    """``"C [mol/l]"``, or ``"phi, theta, psi [deg]"`` for several signals of one unit."""
    units = [display(s)[0] for s in signals]
    if len(set(units)) == 1:
        return f"{', '.join(s.name for s in signals)} [{units[0]}]"
    return ", ".join(f"{s.name} [{u}]" for s, u in zip(signals, units, strict=True))


def draw_state(ax, t: ArrayLike, signal: Signal, *, true: ArrayLike | None = None,
               estimated: ArrayLike | None = None, measured: ArrayLike | None = None,
               reference: ArrayLike | None = None, color: str | None = None,
               named: bool = False) -> None:
    """One state on ``ax``; each series may be None (not drawn) or shorter than ``t`` (the
    first samples: estimates and measurements exist at t_0..t_K-1). ``color`` draws every
    series of this state in one colour (several states on one axis, then ``named`` puts the
    state's name in the legend)."""
    _, k = display(signal)
    t = np.asarray(t, float)
    pre = f"{signal.name} " if named else ""
    if true is not None:
        x = np.asarray(true, float)
        ax.plot(t[:x.size], k * x, color=color or "k", ls="-", lw=1.3, label=f"{pre}true")
    if estimated is not None and np.any(np.isfinite(estimated)):
        x = np.asarray(estimated, float)
        ax.plot(t[:x.size], k * x, color=color or "C0", ls="-.", lw=1.1,
                label=f"{pre}estimated")
    if measured is not None and np.any(np.isfinite(measured)):
        x = np.asarray(measured, float)
        ax.plot(t[:x.size], k * x, color=color or "0.55", ls="none", marker=".", ms=2.5,
                alpha=0.6 if color else 1.0, label=f"{pre}measured")
    if reference is not None:
        x = np.asarray(reference, float)
        ax.step(t[:x.size], k * x, where="post", color=color or "C3", ls="--", lw=1.0,
                label=f"{pre}set point")
    ax.set_ylabel(axis_label([signal]))


def draw_inputs(ax, t: ArrayLike, u: np.ndarray, signals: Sequence[Signal],
                u_min: ArrayLike, u_max: ArrayLike, *, colors: Sequence[str] | None = None,
                labels: Sequence[str] | None = None, bounds: bool = True) -> None:
    """Inputs ``u`` (K x s, or K for one) held from t_k to t_k+1 (``t``: the K+1 sample
    times), with their bounds (:func:`draw_bounds`) unless ``bounds`` is False."""
    t = np.asarray(t, float)
    u = np.asarray(u, float).reshape(len(t) - 1, -1)
    colors = list(colors or _colors(len(signals)))
    for j, sig in enumerate(signals):
        _, k = display(sig)
        name = labels[j] if labels else (sig.name if len(signals) > 1 else "input")
        ax.stairs(k * u[:, j], t, color=colors[j], lw=1.1, baseline=None, label=name)
    if bounds:
        draw_bounds(ax, signals, u_min, u_max, colors=colors if len(signals) > 1 else None)
    ax.set_ylabel(axis_label(signals))


def _colors(n: int) -> list[str]:
    return ["C2"] if n == 1 else [f"C{j}" for j in range(n)]


def draw_bounds(ax, signals: Sequence[Signal], u_min: ArrayLike, u_max: ArrayLike, *,
                colors: Sequence[str] | None = None) -> None:
    """The bounds of the inputs as dotted lines, one legend entry per distinct pair of
    bounds (inputs that share their bounds share a grey line; an input with bounds of its own
    gets them in its colour where ``colors`` is given)."""
    groups: dict[tuple[float, float], list[int]] = {}
    for j, sig in enumerate(signals):
        _, k = display(sig)
        groups.setdefault((k * float(u_min[j]), k * float(u_max[j])), []).append(j)
    for (lo, hi), members in groups.items():
        color = colors[members[0]] if colors and len(members) == 1 else "0.35"
        label = "bounds" if len(signals) == 1 else \
            f"{', '.join(signals[j].name for j in members)} bounds"
        for b in (lo, hi):
            ax.axhline(b, color=color, ls=":", lw=1.0, label=label)
            label = "_nolegend_"


def plot_run(result, plant: Plant, path: str | Path | Sequence[str | Path], title: str = ""):
    """Closed-loop trajectories like the paper's Figs. 3, 8, 11, 12: every state (true and
    estimated, the measurement where a state is measured directly, the set point where it is
    controlled) and every input with its bounds."""
    n, s = plant.n, plant.nu
    rows = n + s
    fig, axes = plt.subplots(rows, 1, figsize=(7, 1.7 * rows + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    y_of_state = measured_states(plant)
    for i, sig in enumerate(plant.states):
        ax = axes[i]
        ref = None
        if i in plant.reference.indices:
            ref = result.r[:, plant.reference.indices.index(i)]
        meas = result.y[:, y_of_state[i]] if i in y_of_state and not plant.full_state else None
        draw_state(ax, result.t, sig, true=result.x[:, i], estimated=result.x_hat[:, i],
                   measured=meas, reference=ref)
        ax.legend(loc="best", fontsize=7, ncol=4)
    for j, sig in enumerate(plant.inputs):
        draw_inputs(axes[n + j], result.t, result.u[:, j], [sig], plant.u_min[j:j + 1],
                    plant.u_max[j:j + 1])
        axes[n + j].legend(loc="best", fontsize=7, ncol=2)
    axes[-1].set_xlabel(f"t [{plant.time_unit}]")
    if result.status != "ok":
        title = f"{title}  ({result.status}: {result.message})".strip()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    paths = [path] if isinstance(path, str | Path) else list(path)
    for p in paths:
        Path(p).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(p, dpi=130)
    plt.close(fig)
