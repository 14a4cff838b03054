"""Extended Kalman filter on the model's CasADi Jacobians: one compiled call per update.

Discrete noise: the model is ``x+ = F(x, u, w)`` with ``w`` of covariance ``Sw`` (the plant's
process-noise intensity) scaled inside F by sqrt(dt) (Euler-Maruyama), so the predicted
covariance is ``A P A' + Gw Sw Gw'`` with ``Gw = dF/dw`` -- for additive noise exactly
``G Sw G' dt``. Measurement noise covariance ``R = diag(std_v^2)``. Uniform noise of the same
std has the same covariances (the EKF only sees second moments).

Per step ONE CasADi call (built once in ``build``, gcc-compiled where a compiler works) does
the prediction ``x(k|k-1) = F(x, u, 0)``, ``P(k|k-1) = A P A' + Gw Sw Gw' + Q_floor`` and the
measurement update in filterpy's ``ExtendedKalmanFilter.update`` form:

    S = C P C' + R,   G = P C' S^-1,   x = x + G (y - h(x)),
    P = (I - G C) P (I - G C)' + G R G'      (Joseph form: P stays symmetric positive)

with ``C = dh/dx`` at the prediction and G the Kalman gain; k = 0 updates the initial estimate
without a prediction. The filter's state stays in the compiled Function's buffers, so a step is one
dispatch and three copies (u, y in, x_hat out) instead of filterpy's dozens of small numpy calls
(``tests/test_estimators.py`` checks that both give the same estimates). The state ping-pongs
between two pairs of arrays ``(x, P)``: the step Function is bound twice
(:meth:`~nmpcbench.core.buffers.BufferedFunction.bound_to`), reading one pair and writing the
other, and the next update reads what the last one wrote, so nothing is copied back.
``reset`` only sets the initial estimate (x_hat0, P0).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from nmpcbench.compute.codegen import Buffered
from nmpcbench.core.interfaces import Problem, check_measurement
from nmpcbench.plugins.validation import nonnegative, positive


class EKF:
    """Extended Kalman filter on the shared discrete model."""

    summary = "extended Kalman filter (filterpy's update form) on the model's CasADi Jacobians"
    needs_true_state = False

    @dataclass(frozen=True)
    class Config:
        """q_scale, r_scale: multiply the plant's Q and R (tuning; 1 = the true noise).
        q_floor: variance added to every diagonal entry of Q, state units^2 per step; keeps the
        filter responsive on plants with (near-)zero process noise."""

        q_scale: float = 1.0
        r_scale: float = 1.0
        q_floor: float = 0.0

        def __post_init__(self) -> None:
            nonnegative("ekf", "q_scale", self.q_scale, "give a factor on the plant's process "
                        "noise covariance (1 = the true noise)")
            positive("ekf", "r_scale", self.r_scale, "give a factor on the plant's measurement "
                     "noise covariance (1 = the true noise)")
            nonnegative("ekf", "q_floor", self.q_floor, "give a variance in state units^2 per "
                        "step (0 = none)")

    def __init__(self, config: Config | None = None) -> None:
        self.config = config or self.Config()
        self._started = False

    def build(self, problem: Problem) -> None:
        plant, model, c = problem.plant, problem.model, self.config
        n, m, nw = model.n, model.ny, model.nw
        x, u, y = ca.SX.sym("x", n), ca.SX.sym("u", model.nu), ca.SX.sym("y", m)
        P = ca.SX.sym("P", n, n)
        w0, v0 = ca.DM.zeros(nw), ca.DM.zeros(m)
        R = model.R * c.r_scale
        A, _, Gw = model.F_jac(x, u, w0)
        Sw = plant.process_noise.cov * c.q_scale
        x_pred = model.F(x, u, w0)
        P_pred = A @ P @ A.T + Gw @ Sw @ Gw.T + np.eye(n) * c.q_floor
        # (x, P, u, y) -> (x(k|k), P(k|k)) with the prediction; (x, P, y) for k = 0 without
        step = Buffered(ca.Function("ekf_predict_correct", [x, P, u, y],
                                    list(_correct(model, x_pred, P_pred, y, R, v0))))
        first = Buffered(ca.Function("ekf_correct", [x, P, y],
                                     list(_correct(model, x, P, y, R, v0))))
        # the filter's state (x, P) lives in two pairs of arrays, a and b: step[0] reads a and
        # writes b, step[1] reads b and writes a; the first update (x_hat0, P0) writes a
        a, b = step.inputs[:2], step.outputs
        u_in, y_in = step.inputs[2:]
        self._step = (step, step.bound_to([*b, u_in, y_in], a))
        self._first = first.bound_to([*first.inputs[:2], y_in], a)
        self._state = ([arr.reshape(-1) for arr in a], [arr.reshape(-1) for arr in b])
        self._u_in, self._y_in = u_in.reshape(-1), y_in.reshape(-1)
        self._side = 0  # self._state[self._side] holds the last update's (x, P)
        self.n, self.m = n, m
        self._x0, self._P0 = plant.x_hat0.copy(), plant.P0.copy()

    def reset(self, rng: np.random.Generator) -> None:
        # the first update's inputs, and pair a for a run that starts at k > 0
        for x_arr, P_arr in ((self._first.inputs[0], self._first.inputs[1]),
                             self._step[0].inputs[:2]):
            x_arr.reshape(-1)[:] = self._x0
            P_arr[...] = self._P0.T  # CasADi's column-major layout
        self._side = 0
        self._started = False

    @property
    def P(self) -> np.ndarray | None:
        """P(k|k) of the last update (state units^2); None before the first."""
        if not self._started:
            return None
        return self._state[self._side][1].reshape(self.n, self.n).T.copy()

    def update(self, k: int, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        self._y_in[:] = check_measurement(y, self.m, k, "EKF")
        if k > 0:  # predict x(k|k-1), P(k|k-1) with the input applied over the step; correct
            self._u_in[:] = u_prev
            self._step[self._side]()
            self._side = 1 - self._side
        else:
            self._first()
            self._side = 0
        self._started = True
        return self._state[self._side][0].copy()


def _correct(model, x: ca.SX, P: ca.SX, y: ca.SX, R: np.ndarray,
             v0: ca.DM) -> tuple[ca.SX, ca.SX]:
    """The measurement update of the module docstring (filterpy's form), symbolically."""
    C = model.H_jac(x)
    S = C @ P @ C.T + R
    PCt = P @ C.T
    gain = PCt @ ca.inv(S)
    I_GC = ca.DM.eye(x.numel()) - gain @ C
    return x + gain @ (y - model.H(x, v0)), I_GC @ P @ I_GC.T + gain @ R @ gain.T
