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
dispatch and a few copies instead of filterpy's dozens of small numpy calls
(``tests/test_estimators.py`` checks that both give the same estimates).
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
        self._step = Buffered(ca.Function("ekf_predict_correct", [x, P, u, y],
                                          list(_correct(model, x_pred, P_pred, y, R, v0))))
        self._first = Buffered(ca.Function("ekf_correct", [x, P, y],
                                           list(_correct(model, x, P, y, R, v0))))
        # the filter's state lives in the step Function's input buffers (CasADi's layout)
        self._x_in, self._P_in, self._u_in, self._y_in = (a.reshape(-1)
                                                          for a in self._step.inputs)
        self._x_out, self._P_out = (a.reshape(-1) for a in self._step.outputs)
        self.n, self.m = n, m
        self._x0, self._P0 = plant.x_hat0.copy(), plant.P0.copy()

    def reset(self, rng: np.random.Generator) -> None:
        for f in (self._step, self._first):
            f.inputs[0].reshape(-1)[:] = self._x0
            f.inputs[1][...] = self._P0.T  # CasADi's column-major layout
        self._started = False

    @property
    def P(self) -> np.ndarray | None:
        """P(k|k) of the last update (state units^2); None before the first."""
        if not self._started:
            return None
        return self._P_out.reshape(self.n, self.n).T.copy()

    def update(self, k: int, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        y = check_measurement(y, self.m, k, "EKF")
        if k > 0:  # predict x(k|k-1), P(k|k-1) with the input applied over the step; correct
            self._u_in[:] = u_prev
            self._y_in[:] = y
            self._step()
        else:
            self._first.inputs[2].reshape(-1)[:] = y
            self._first()
            self._x_out[:] = self._first.outputs[0].reshape(-1)
            self._P_out[:] = self._first.outputs[1].reshape(-1)
        self._x_in[:] = self._x_out  # the next step starts from this estimate
        self._P_in[:] = self._P_out
        self._started = True
        return self._x_out.copy()


def _correct(model, x: ca.SX, P: ca.SX, y: ca.SX, R: np.ndarray,
             v0: ca.DM) -> tuple[ca.SX, ca.SX]:
    """The measurement update of the module docstring (filterpy's form), symbolically."""
    C = model.H_jac(x)
    S = C @ P @ C.T + R
    PCt = P @ C.T
    gain = PCt @ ca.inv(S)
    I_GC = ca.DM.eye(x.numel()) - gain @ C
    return x + gain @ (y - model.H(x, v0)), I_GC @ P @ I_GC.T + gain @ R @ gain.T
