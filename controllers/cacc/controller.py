"""The CACC controller: build constructs everything, reset starts an episode, step runs the
algorithm of one time step (its inner loop behind :class:`~.loops.InnerLoop`)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, ClassVar

import numpy as np

from nmpcbench.compute.limits import check_horizon, rollout_bytes_per_instruction
from nmpcbench.compute.rollout import Rollout
from nmpcbench.controllers.cacc.colony import Box
from nmpcbench.controllers.cacc.config import Config, Settings, resolve
from nmpcbench.controllers.cacc.fused import FusedLoop
from nmpcbench.controllers.cacc.loops import InnerLoop, LoopSpec, NumpyLoop
from nmpcbench.controllers.cacc.propagation import sigma_v
from nmpcbench.core.constraints import bounds
from nmpcbench.core.interfaces import Problem, Step, check_measurement
from nmpcbench.plugins.estimating import Estimating
from nmpcbench.plugins.space import DeclaredSpace

#: the implementations of the inner loop, by ``Config.inner_loop``
LOOP_CLASSES: dict[str, type[NumpyLoop] | type[FusedLoop]] = {"numpy": NumpyLoop,
                                                              "fused": FusedLoop}


class CACC:
    """Continuous ant colony controller (see the package docstring)."""

    summary = "continuous ant colony controller (the paper): joint estimation and control"
    #: default search space of ``tune = "default"``: Table 2's weights of eq. 13 and the
    #: control random walk's std sigma_v (input units; the box holds Table 2's values of
    #: every paper problem)
    tune_space: ClassVar[DeclaredSpace] = {"w_EE": (0.1, 100.0), "w_TE": (0.5, 500.0),
                                           "w_CE": (0.01, 10.0), "w_CS": (1e-3, 1.0),
                                           "sigma_v": (1e-3, 10.0)}

    Config = Config

    def __init__(self, config: Config | None = None) -> None:
        self.config = config or Config()
        self.needs_true_state = False
        self.settings: Settings | None = None
        self.eval_path = "not built"
        self.estimating: Estimating | None = None  # a named estimator (``estimator``)

    def describe(self) -> dict[str, Any]:
        out = self.settings.record() if self.settings is not None else asdict(self.config)
        out["eval_path_used"] = self.eval_path
        if self.estimating is not None:
            out.update(self.estimating.describe())
        return out

    # construction ---------------------------------------------------------------------------
    def build(self, problem: Problem) -> None:
        plant, model = problem.plant, problem.model
        st = self.settings = resolve(self.config, plant, problem.dt, problem)
        self.model, self.problem, self.plant = model, problem, plant
        self.estimate = st.mode == "joint"  # the colony estimates the state
        self.sequential = self.estimate and st.coupling == "sequential"
        self._build_estimating(problem)
        self.nx = model.n if self.estimate else 0
        self.D = self.nx + st.T_c * model.nu  # the augmented state: x(k), u(k..k+T_c-1)
        check_horizon("cacc", "T_p", st.T_p, problem,
                      bytes_per_instruction=rollout_bytes_per_instruction(st.eval_path),
                      batch_floats_per_step=st.N * (st.l_max + 4) * (model.n + model.ny
                                                                   + 3 * model.nu),
                      what="its colony's rollout")
        self.stab = plant.stabilizer if st.stabilizer else None
        weights = self._weights()
        # zero-intensity noise (the quadrotor's default) would only cost draws
        noisy = model.nw > 0 and any(sd > 0 for sd in plant.process_noise.std)
        shared_x0 = not (self.estimate and not self.sequential)
        self.rollout = Rollout(model, st.T_p, st.N, shared_x0=shared_x0,
                               noise=st.prediction_noise and noisy, stabilizer=self.stab,
                               path=st.eval_path)
        self.sigma_v = sigma_v(st, model.nu)
        self._build_loop(weights)
        if self.estimate and st.state_init == "prior":  # initial ants ~ N(x_hat0, P0)
            self._chol0 = np.linalg.cholesky(plant.P0 + 1e-300 * np.eye(plant.n))

    def _build_estimating(self, problem: Problem) -> None:
        """A named estimator gives x_hat(k) (the ants search u only); the colony's own needs
        the measurements."""
        st = self.settings
        self.needs_true_state = not self.estimate
        self.estimating = None
        if st.estimator != "colony":
            self.estimating = Estimating("cacc", st.estimator, st.estimator_params)
            self.estimating.build(problem)
            self.needs_true_state = self.estimating.needs_true_state

    def _weights(self) -> np.ndarray:
        """Eq. 13 weights in the order of the rollout's TERMS; the constraint term only where
        it acts (without it the ranking is the paper's, bit for bit)."""
        st = self.settings
        weights = np.array([st.w_EE, st.w_prior, st.w_TE, st.w_CE, st.w_CS, st.w_con])
        if not (self.plant.constraints and st.w_con > 0):
            weights = weights[:5]
        if not self.estimate:
            weights[:2] = 0.0
        return weights

    def _build_loop(self, weights: np.ndarray) -> None:
        """The augmented box, the pheromone floor, the cost scales and the inner loop."""
        st, plant, nx, Tc = self.settings, self.plant, self.nx, self.settings.T_c
        floor_x = st.sigma_floor * np.sqrt(np.diag(plant.P0))[:nx]
        floor_u = np.tile(self.sigma_v if st.sigma_floor > 0 else 0.0 * self.sigma_v, Tc)
        self.box = Box(np.concatenate([plant.x_min[:nx], np.tile(plant.u_min, Tc)]),
                       np.concatenate([plant.x_max[:nx], np.tile(plant.u_max, Tc)]),
                       st.bounds)
        q_prior = 1.0 / np.maximum(np.diag(plant.P0), 1e-300)  # arrival cost scale P0^-1
        # the constraint term: each violation in its constraint's scale (core.constraints)
        q_con = 1.0 / bounds(plant.constraints)[2] if plant.constraints else None
        spec = LoopSpec(self.rollout, self.box, st, nx, self.sequential,
                        np.concatenate([floor_x, floor_u]), weights, q_prior, st.eval_path, q_con)
        self.loop: InnerLoop = LOOP_CLASSES[st.inner_loop](spec)
        self.chi = self.loop.chi  # the colony (N, D), in the loop's memory
        self.eval_path = self.loop.path

    def reset(self, rng: np.random.Generator) -> None:
        plant = self.plant
        if self.estimating is not None:
            self.estimating.reset(rng)
        self.rng = rng
        self.u_applied = plant.u0.copy()  # u(k-1) as applied
        # the decision before t = 0: u0 minus what the stabilizer would add at the estimate
        self.u_dec = plant.u0 - (self._u_st(plant.x_hat0) if self.stab is not None else 0.0)
        self.x_hat = plant.x_hat0.copy()
        self.carried: np.ndarray | None = None

    def _u_st(self, x_hat: np.ndarray) -> np.ndarray:
        return np.asarray(self.stab(x_hat, self.u_applied)).ravel()

    # one time step ---------------------------------------------------------------------------
    def step(self, k: int, y: np.ndarray) -> Step:
        st, rng, loop = self.settings, self.rng, self.loop
        y = check_measurement(y, self.model.n if self.needs_true_state else self.model.ny, k,
                              "cacc")
        if self.estimating is not None:  # the state the colony's controls predict from
            y = self.estimating.update(k, y, self.u_applied)
        loop.draw(rng)  # the step's random numbers for the inner loop, drawn up front

        # 1. initial colony (k = 0) or propagation of the previous one (eqs. 7, 9, 10)
        if k == 0:
            self._initialize(rng)
        else:
            loop.propagate(rng, self.u_dec, self.u_applied, self.x_hat,
                           self.carried if st.carry_best else None)
        r = self.problem.reference_window(k + 1 if st.preview else k, st.T_p if st.preview else 1,
                                          now=k)

        # 2. inner loop (eqs. 11-18) on the whole augmented state, or state then controls
        res = loop.search(y, self.u_dec, self.u_applied, r, carried=st.carry_best and k > 0)
        self.carried = res.best  # (res holds arrays of its own: views on them are kept)
        self.x_hat = res.chi_hat[:self.nx] if self.estimate else y.copy()

        # 3. the control to apply: first element of the estimated sequence (eq. 19)
        self.u_plan = res.chi_hat[self.nx:].reshape(st.T_c, -1)
        self.u_dec = self.u_plan[0]
        u = self.u_dec + (self._u_st(self.x_hat) if self.stab is not None else 0.0)
        self.u_applied = np.minimum(np.maximum(u, self.plant.u_min), self.plant.u_max)
        return Step(u=self.u_applied.copy(), x_hat=self.x_hat.copy(),
                    info={"J_min_last": res.J_min})

    def _initialize(self, rng: np.random.Generator) -> None:
        """k = 0: ants in the augmented box (uniform) or around the initial estimate."""
        st, plant, nx, n_ants = self.settings, self.plant, self.nx, self.settings.N
        u01 = rng.random((n_ants, self.D))
        chi = self.box.uniform(u01)
        if self.estimate and st.state_init == "uniform" and st.init_box is not None:
            half = st.init_box * np.sqrt(np.diag(plant.P0))[:nx]
            lo = np.maximum(plant.x_hat0[:nx] - half, plant.x_min[:nx])
            hi = np.minimum(plant.x_hat0[:nx] + half, plant.x_max[:nx])
            chi[:, :nx] = lo + u01[:, :nx] * (hi - lo)
        if self.estimate and st.state_init == "prior":
            chi[:, :nx] = plant.x_hat0 + rng.standard_normal((n_ants, nx)) @ self._chol0.T
        if st.control_init == "walk":  # eq. 10 from u(-1)
            steps = rng.standard_normal((n_ants, st.T_c, self.model.nu)) * self.sigma_v
            chi[:, nx:] = (self.u_dec + np.cumsum(steps, axis=1)).reshape(n_ants, -1)
        np.clip(chi, self.box.lo, self.box.hi, out=chi)
        self.chi[...] = chi
        self.loop.x_prior[...] = plant.x_hat0
