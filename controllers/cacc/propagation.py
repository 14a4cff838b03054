"""From one time step to the next: the colony's propagation (eqs. 7, 9, 10), in numpy.

At every step after the first the inner loop's :meth:`~.loops.InnerLoop.propagate` moves the
final colony of the previous step forward before the search: with ``carry_best`` the previous
best point becomes ant 0 (the final ants are i.i.d. pheromone samples, so which one it
replaces is immaterial); the controls as a random walk (``control_propagation``: ``"eq7"``
re-anchors element 0 at u_hat(k-1) and adds v to each element, ``"walk"`` is eq. 10 as a
chain from u_hat(k-1), ``"shift"`` shifts the plan one step, the last element repeated, and
adds v); the states (joint mode) through F with u(k-1) and process noise (eq. 9), and the
arrival cost's centre F(x_hat(k-1), u(k-1)); then every ant back into the box.

The random numbers, in this order: the walk's normals (N, T_c, s) times sigma_v, the process
noise (N, nw) in joint mode, the uniforms (N, D) of ``bounds="resample"``
(:func:`draw_propagation`). :class:`Propagation` is the reference (the numpy loop); the fused
loop computes the same from the same draws inside its compiled call
(:func:`nmpcbench.controllers.cacc.fused_graph.propagate`).
"""

from __future__ import annotations

import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.controllers.cacc.colony import Box
from nmpcbench.controllers.cacc.compiling import compiled
from nmpcbench.controllers.cacc.config import Settings
from nmpcbench.core.model import DiscreteModel
from nmpcbench.core.noise import NoiseModel


def draw_noise(noise: NoiseModel, rng: np.random.Generator, out: np.ndarray) -> None:
    """``out[...] = noise.sample(rng, out.shape[:-1])`` without the temporary: the same numbers
    from the same draws (Gaussian noise straight into ``out``, a C-contiguous array)."""
    if noise.kind == "gaussian":
        rng.standard_normal(out=out)
        out *= noise.std
    else:
        out[...] = noise.sample(rng, out.shape[:-1])


def sigma_v(st: Settings, s: int) -> np.ndarray:
    """The random walk's std per input (s,)."""
    return np.broadcast_to(np.asarray(st.sigma_v, dtype=float), (s,)).copy()


def draw_propagation(rng: np.random.Generator, sigma: np.ndarray, V: np.ndarray,
                     noise: NoiseModel, w: np.ndarray | None, u01: np.ndarray | None) -> None:
    """The propagation's random numbers (module docstring), into ``V`` (N, T_c, s), ``w``
    (N, nw; None: control-only mode) and ``u01`` (N, D; None: no resampling)."""
    rng.standard_normal(out=V)
    V *= sigma
    if w is not None:
        draw_noise(noise, rng, w)
    if u01 is not None:
        rng.random(out=u01)


class Propagation:
    """The numpy propagation of a colony ``chi`` (N, D), in place.

    Args:
        model: the shared discrete model.
        st: resolved settings.
        nx: state dimensions in the augmented state (0 in control-only mode).
        chi: the colony (N, D) it moves.
        x_prior: (n,) where it writes the arrival cost's centre (joint mode).
        box: the augmented-state box and bounds method.
        path: evaluation path of the batched F.
    """

    def __init__(self, model: DiscreteModel, st: Settings, nx: int, chi: np.ndarray,
                 x_prior: np.ndarray, box: Box, path: str) -> None:
        n_ants, self.method = st.N, st.control_propagation
        self.nx, self.chi, self.x_prior, self.box = nx, chi, x_prior, box
        self.sigma = sigma_v(st, model.nu)
        self.noise = model.plant.process_noise
        self.U = chi[:, nx:].reshape(n_ants, st.T_c, model.nu)  # a view: writes go to chi
        if not np.shares_memory(self.U, chi):
            raise RuntimeError("cacc: the colony's controls must be a view on the colony")
        self.V = np.zeros(self.U.shape)
        self.u01 = np.zeros(chi.shape) if st.bounds == "resample" else None
        self.F: Buffered | None = None
        if nx:  # batched F for the ants (eq. 9) and the estimate's prediction (column N)
            self.F = compiled(model.F_map(n_ants + 1), path)
            self.F.inputs[2][n_ants] = 0.0  # the estimate's prediction is noise-free

    def __call__(self, rng: np.random.Generator, u_dec: np.ndarray, u_applied: np.ndarray,
                 x_hat: np.ndarray, carried: np.ndarray | None) -> None:
        """Propagate ``chi``: ``u_dec``/``u_applied`` = the decision and the input of k-1,
        ``x_hat`` = x_hat(k-1), ``carried`` = the previous best point (None: not carried)."""
        chi, nx, n_ants, F = self.chi, self.nx, self.chi.shape[0], self.F
        draw_propagation(rng, self.sigma, self.V, self.noise,
                         None if F is None else F.inputs[2][:n_ants], self.u01)
        if carried is not None:
            chi[0] = carried
        U, V = self.U, self.V
        if self.method == "eq7":  # new[i] = old[i] + v, old[0] := u_hat(k-1)
            U[:, 0] = u_dec
            U += V
        elif self.method == "walk":  # eq. 10 as a chain from u_hat(k-1)
            U[...] = u_dec + np.cumsum(V, axis=1)
        else:  # shift the plan one step, repeat the last element
            U[:, :-1] = U[:, 1:]
            U += V
        if F is not None:
            F.inputs[0][:n_ants] = chi[:, :nx]
            F.inputs[0][n_ants] = x_hat
            F.inputs[1][...] = u_applied
            F()
            chi[:, :nx] = F.outputs[0][:n_ants]
            self.x_prior[...] = F.outputs[0][n_ants]  # F(x_hat(k-1), u(k-1)): arrival cost
        self.box.apply(chi, self.u01)
