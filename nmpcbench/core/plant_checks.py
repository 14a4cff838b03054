"""The checks of a plant's definition, each one job with its own message.

:class:`~nmpcbench.core.model.Plant` runs them in its ``__post_init__``, in a fixed order (the
functions' sizes first, then the noise, the vectors and matrices, the bounds, the times, the
initial states, the set points, the success band, the preview, the true model, the
constraints and the criteria); each raises a one-line :class:`ConfigError` naming the plant, the
field and the fix, or returns the field's normalized value (read-only arrays, tuples, ints).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from nmpcbench.core.errors import ConfigError

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant


def vector(value: Any, n: int, what: str) -> np.ndarray:
    """``value`` as a read-only vector of ``n`` finite floats (a scalar: every entry);
    ``what`` names the field in the message."""
    if np.ndim(value) == 0:  # a bare scalar applies to every component
        value = np.full(n, value, dtype=float)
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != n:
        raise ConfigError(f"{what} has {arr.size} entries but needs {n}; give a length-{n} list")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{what} = {arr.tolist()} contains NaN or inf; give finite numbers")
    arr.setflags(write=False)
    return arr


def _read_only(arr: np.ndarray) -> np.ndarray:
    """A read-only copy of ``arr``."""
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


def noise_gain(name: str, value: Any, n: int) -> np.ndarray:
    """``G`` as a read-only ``(n, nw)`` matrix of finite numbers (a 1-D row for one state)."""
    G = np.asarray(value, dtype=float)
    if G.ndim == 1 and n == 1:
        G = G.reshape(1, -1)
    if G.ndim != 2 or G.shape[0] != n or not np.all(np.isfinite(G)):
        raise ConfigError(
            f"plant {name}: G has shape {G.shape} but must be an (n, nw) = ({n}, nw) "
            "matrix of finite numbers: one row per state, one column per process-noise "
            "component (np.zeros((n, 0)) for none)")
    return _read_only(G)


def check_noise_dims(p: Plant) -> None:
    """The process noise has one component per column of ``G``, the measurement noise one per
    output."""
    if p.process_noise.dim != p.G.shape[1]:
        raise ConfigError(
            f"plant {p.name}: process noise has {p.process_noise.dim} components but "
            f"G has {p.G.shape[1]} columns"
        )
    if p.measurement_noise.dim != len(p.outputs):
        raise ConfigError(f"plant {p.name}: measurement noise needs {len(p.outputs)} components")


def covariance(name: str, value: Any, n: int) -> np.ndarray:
    """``P0`` as a read-only symmetric PSD ``(n, n)`` matrix (a 1-D value is its diagonal)."""
    P0 = np.asarray(value, dtype=float)
    if P0.ndim == 1:
        P0 = np.diag(vector(P0, n, f"{name}.P0 (diagonal)"))
    if P0.shape != (n, n) or not np.allclose(P0, P0.T) or np.any(np.linalg.eigvalsh(P0) < 0):
        raise ConfigError(f"{name}.P0 must be a symmetric PSD {n}x{n} matrix or diagonal")
    return _read_only(P0)


def check_bounds_order(p: Plant) -> None:
    """``u_min <= u_max`` and ``x_min <= x_max`` in every component."""
    for lo, hi in (("u_min", "u_max"), ("x_min", "x_max")):
        bad = np.flatnonzero(getattr(p, lo) > getattr(p, hi))
        if bad.size:
            raise ConfigError(
                f"{p.name}: {lo} > {hi} at index {bad.tolist()}; bounds cross, swap them"
            )


def check_times(p: Plant) -> None:
    """``dt`` is positive and ``duration`` at least one sampling time."""
    if not (np.isfinite(p.dt) and p.dt > 0):
        raise ConfigError(f"{p.name}: dt = {p.dt} must be a positive number")
    if not (np.isfinite(p.duration) and p.duration >= p.dt):
        raise ConfigError(f"{p.name}: duration = {p.duration} must be >= dt = {p.dt}")


def check_initial_states(p: Plant) -> None:
    """The true initial state and the initial estimate lie in the plausible box."""
    for key in ("x0", "x_hat0"):
        val = getattr(p, key)
        if np.any(val < p.x_min) or np.any(val > p.x_max):
            raise ConfigError(
                f"{p.name}: {key} = {val.tolist()} lies outside the plausible state box "
                f"[{p.x_min.tolist()}, {p.x_max.tolist()}]; move it inside or widen "
                "x_min/x_max"
            )


def check_reference(p: Plant) -> None:
    """The reference controls states of the plant, and every set point lies in the plausible
    box."""
    n = len(p.states)
    if any(i < 0 or i >= n for i in p.reference.indices):
        raise ConfigError(f"{p.name}: reference indices must lie in 0..{n - 1}")
    idx = list(p.reference.indices)
    box_lo, box_hi = p.x_min[idx], p.x_max[idx]
    names = [p.states[i].name for i in idx]
    for row in p.reference.values:
        r = np.asarray(row)
        if np.any(r < box_lo) or np.any(r > box_hi):
            raise ConfigError(
                f"{p.name}: set point {dict(zip(names, r.tolist(), strict=True))} lies "
                f"outside the plausible state box ("
                f"{dict(zip(names, box_lo.tolist(), strict=True))} .. "
                f"{dict(zip(names, box_hi.tolist(), strict=True))}); choose a set point the "
                "plant can reach, or widen x_min/x_max")


def success_band(p: Plant) -> tuple[float, ...]:
    """The band per controlled state (none given: inf, any error succeeds); positive."""
    nc = len(p.reference.indices)
    given = p.success_band if len(p.success_band) else np.inf
    band = tuple(float(b) for b in np.broadcast_to(np.asarray(given, float), (nc,)))
    if any(b <= 0 for b in band):
        raise ConfigError(f"{p.name}: success_band {band} must be positive")
    return band


def _is_whole(value: Any) -> bool:
    """Whether ``value`` is a finite whole number >= 0 (an int, or a float such as 3.0; not a
    bool)."""
    return (not isinstance(value, bool) and isinstance(value, int | float)
            and bool(np.isfinite(value)) and int(value) == value and value >= 0)


def preview(name: str, value: Any) -> int | None:
    """The preview as an int of samples >= 0, or None (not declared)."""
    if value is None:
        return None
    if not _is_whole(value):
        raise ConfigError(f"{name}: preview = {value!r} must be a whole number "
                          "of samples >= 0 (or leave it out)")
    return int(value)


def check_true_model(p: Plant) -> None:
    """The true plant's integrator is known and takes at least one substep."""
    from nmpcbench.core.model import METHODS

    if p.true_method not in METHODS:
        raise ConfigError(f"{p.name}: true_method = {p.true_method!r} is unknown; use one of "
                          f"{list(METHODS)}")
    if not _is_whole(p.true_substeps) or p.true_substeps < 1:
        raise ConfigError(f"{p.name}: true_substeps = {p.true_substeps!r} must be a whole "
                          "number >= 1")


def check_function(name: str, key: str, fn: Any, n: int, nu: int, ny: int) -> None:
    """``fn`` (the plant's ``f`` or ``h``, by ``key``) is a CasADi Function of the declared
    sizes: ``f(x[n], u[nu]) -> [n]``, ``h(x[n]) -> [ny]``."""
    drift = key == "f"
    want_in, want_out = ((n, nu), n) if drift else ((n,), ny)
    sig = f"{key}(x[{n}]{', u[' + str(nu) + ']' if drift else ''}) -> [{want_out}]"
    if not isinstance(fn, ca.Function):
        raise ConfigError(
            f"plant {name}: {key} is a {type(fn).__name__}, not a CasADi Function; "
            f"build it as casadi.Function('{key}', [x{', u' if drift else ''}], "
            f"[expr]) with the signature {sig}")
    ins = tuple(fn.numel_in(i) for i in range(fn.n_in()))
    outs = fn.numel_out(0) if fn.n_out() else None
    if ins != want_in or outs != want_out or fn.n_out() != 1:
        raise ConfigError(
            f"plant {name}: {key} takes inputs of sizes {list(ins)} and returns "
            f"{[fn.numel_out(i) for i in range(fn.n_out())]}, but the plant declares "
            f"{n} states, {nu} inputs and {ny} outputs: {key} must be {sig}")


def check_objectives(p: Plant) -> None:
    """``objectives`` maps names to :class:`~nmpcbench.core.objective.Objective` s."""
    from nmpcbench.core.objective import Objective

    if not isinstance(p.objectives, dict) or not all(
            isinstance(k, str) and isinstance(v, Objective) for k, v in p.objectives.items()):
        raise ConfigError(f"{p.name}: objectives must map names to "
                          "nmpcbench.core.objective.Objective objects")


def criteria(p: Plant) -> tuple[str, ...] | None:
    """``criteria`` (a name or names) as some of the controlled states, each once, in their
    order; None stays None (all of them)."""
    if p.criteria is None:
        return None
    names = [p.states[i].name for i in p.reference.indices]
    crit = (p.criteria,) if isinstance(p.criteria, str) else tuple(p.criteria)
    known = all(isinstance(c, str) and c in names for c in crit)
    if not crit or not known or len(set(crit)) != len(crit):
        raise ConfigError(f"{p.name}: criteria = {list(crit)!r}: name some of the "
                          f"controlled states {names}, each once")
    return tuple(c for c in names if c in crit)
