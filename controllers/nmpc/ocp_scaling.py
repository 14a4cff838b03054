"""The scaling of the NMPC decision variables, the cost's normalization, and the physical
bounds written as scaled simple bounds: shared by the nominal OCP (:mod:`.ocp`) and the
scenario tree (:mod:`.multistage`), so that both scale and bound alike."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nmpcbench.core.constraints import Constraint
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import Plant
from nmpcbench.plugins.weights import error_scale

if TYPE_CHECKING:
    from nmpcbench.controllers.nmpc.ocp import OcpSpec


@dataclass(frozen=True, eq=False)
class Scaling:
    """Offsets and scales, physical = offset + scale * scaled (:mod:`.ocp`'s docstring).

    Attributes:
        x_off, x_sc: centre and half-width of the plant's plausible box (state units).
        u_off, u_sc: centre and half-width of the input range (input units).
        vx_off, vx_sc, vu_off, vu_sc: those of the decision variables: the box's and the
            input range's with ``scaling = "box"``, 0 and 1 with ``"none"``.
        z_off, z_sc: the same for z = (x, u_prev).
        e_c: the error scale of each controlled state (the tracking normalization).
        du_c: the width of each input's range (the rate and effort normalization).
        Q, R, S: the physical tracking, rate and effort weights ``q / e_c^2``, ``r / du_c^2``,
            ``s / du_c^2``.
    """

    x_off: np.ndarray
    x_sc: np.ndarray
    u_off: np.ndarray
    u_sc: np.ndarray
    vx_off: np.ndarray
    vx_sc: np.ndarray
    vu_off: np.ndarray
    vu_sc: np.ndarray
    z_off: np.ndarray
    z_sc: np.ndarray
    e_c: np.ndarray
    du_c: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray


def scaling_of(plant: Plant, spec: OcpSpec) -> Scaling:
    """The :class:`Scaling` of ``plant`` under ``spec.scaling``; a ConfigError where an input
    has no range (a fixed input cannot be optimized)."""
    x_off, x_sc = (plant.x_max + plant.x_min) / 2, (plant.x_max - plant.x_min) / 2
    u_off, u_sc = (plant.u_max + plant.u_min) / 2, (plant.u_max - plant.u_min) / 2
    if np.any(u_sc <= 0):
        raise ConfigError("nmpc: every input needs u_max > u_min (a fixed input cannot be "
                          "optimized); widen the bounds")
    if spec.scaling == "box":  # decision variables scaled by the plausible box and inputs
        vx_off, vx_sc, vu_off, vu_sc = x_off, x_sc, u_off, u_sc
    else:  # physical units (for comparison: the same OCP, other numbers)
        vx_off, vx_sc = np.zeros(x_off.size), np.ones(x_off.size)
        vu_off, vu_sc = np.zeros(u_off.size), np.ones(u_off.size)
    e_c = error_scale(plant)  # the normalization of controllers.weights
    du_c = 2 * u_sc
    return Scaling(x_off=x_off, x_sc=x_sc, u_off=u_off, u_sc=u_sc, vx_off=vx_off, vx_sc=vx_sc,
                   vu_off=vu_off, vu_sc=vu_sc, z_off=np.concatenate([vx_off, vu_off]),
                   z_sc=np.concatenate([vx_sc, vu_sc]), e_c=e_c, du_c=du_c,
                   Q=spec.q / e_c**2, R=spec.r / du_c**2, S=spec.s_effort / du_c**2)


def cost_scale(spec: OcpSpec, sc: Scaling, controlled: np.ndarray, has_slacks: bool) -> float:
    """``Ocp.cost_scale``: the largest curvature of the cost's squares in the scaled decision
    variables (tracking, rate, effort and slack terms), at least 1."""
    curv = [2 * spec.constraint_weight_sq if has_slacks else 0.0]
    return max(1.0, float(np.max(np.concatenate([
        2 * sc.Q * sc.vx_sc[controlled] ** 2,
        2 * (spec.r + spec.s_effort) * (2 * sc.vu_sc / sc.du_c) ** 2, curv]))))


def input_bounds(spec: OcpSpec, sc: Scaling) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Scaled ``u_min``, ``u_max`` of a u-part of z, pulled inside by ``bound_margin``."""
    lim = 1.0 - 2 * spec.bound_margin
    if spec.scaling == "box":
        return -lim, lim
    return sc.u_off - lim * sc.u_sc, sc.u_off + lim * sc.u_sc


def rate_bounds(spec: OcpSpec, sc: Scaling) -> tuple[np.ndarray, np.ndarray] | None:
    """Scaled bounds of a rate decision from ``du_max`` (None: no rate bound)."""
    if spec.du_max is None:
        return None
    return -spec.du_max / (2 * sc.vu_sc), spec.du_max / (2 * sc.vu_sc)


def bound_states(lbx: np.ndarray, ubx: np.ndarray, x_starts: Iterable[int],
                 simple: Sequence[Constraint], plant: Plant, sc: Scaling) -> None:
    """Tighten (in place) the bounds of the x-parts starting at ``x_starts`` by the hard state
    constraints ``simple`` (scaled)."""
    states = [sig.name for sig in plant.states]
    starts = list(x_starts)
    for c in simple:
        j = states.index(c.signal)
        lo, hi = (c.lower - sc.vx_off[j]) / sc.vx_sc[j], (c.upper - sc.vx_off[j]) / sc.vx_sc[j]
        for start in starts:
            k = start + j
            lbx[k] = max(lbx[k], lo)
            ubx[k] = min(ubx[k], hi)
