"""Table 2 parameters for a plant the paper does not cover, derived from what the plant declares.

The paper's Table 2 (``controllers/data/parameters.csv``) stays the default on its own problems.
On any other plant, every Table 2 parameter left at ``None`` follows from the plant:

- ``T_p``: the prediction horizon of the other predictive controllers
  (:func:`nmpcbench.controllers.linearization.plant_horizon`: about two dominant time
  constants of the linearization, 10 to 40 steps, 10 where the linearization has no time
  scale), capped at :data:`T_P_MAX` steps: every step of horizon adds ``s`` dimensions to the
  colony's search space.
- ``sigma_v``: the control random walk's std per step, :data:`SIGMA_V_FRACTION` of each input's
  range (``u_max - u_min``), one value per input. Over a horizon of ``T_p`` steps the walk
  spreads ``sqrt(T_p) sigma_v``, a fifth of the range at 16 steps. (The paper's values are
  far smaller, 2.5e-4 of the range on the CSTR, and freeze the first random input there.)
- ``N``: ants, twice the dimension of the search space ``D = n + T_p s`` (``T_p s`` when the
  state is given), within :data:`N_RANGE`; ``l_max``: :data:`L_MAX` iterations (Table 2: 20 to
  30 ants, 10 to 20 iterations, for D = 6 to 24).
- Weights (eq. 13; each term is normalized by the worst ant's, so only their ratios matter):
  ``w_TE = 10``; ``w_CS = 0.1`` (Table 2's value on every problem); ``w_CE = 0``: eq. 16
  penalizes |u|^2, which pulls the input towards zero and biases the set point wherever the
  steady input is not zero; ``w_EE = w_TE * clip(s_y / s_v, 1, 100)``, with ``s_y = sqrt(tr(C
  P0 C'))`` the prior spread of the measurement (C the output Jacobian at x_hat0) and ``s_v =
  sqrt(tr(R))`` the measurement noise: the more a measurement says about the state compared
  with the prior, the more the innovation counts (on the CSTR this gives 2 w_TE, the ratio of
  Table 2). With a noise-free measurement of the full state (``control_only``) w_EE is unused.

Not a Table 2 parameter, where the paper has no row: the estimator (``estimator = None``,
:func:`colony_estimator`). The colony's estimate ranks each ant's state by eq. 14's innovation,
which compares the current measurement only (a window of :data:`COLONY_WINDOW` sample), plus
the arrival cost towards the prediction of the previous estimate (``w_prior``, the robust
variants). A window of one sample sees every state only where the measurement Jacobian C (at
x_hat0) has rank n: the rank test of the window's observability matrix ``[C; C A; ...]`` with
one block row (columns scaled by the plausible box). Where it has not (an unmeasured velocity,
heat flow or level), the unmeasured states are fixed by the arrival cost's fixed prior weight
and the search's spread alone, and the colony's estimate drifts: measured on the test-only
plants (``tests/plants_testonly.py``, held-out seeds 10000-10004,
``benchmarks/defaults_any_plant.py``), the colony's estimate gave 0 to 1 of 5 successes on the
oscillator, 0 of 5 on the inverted pendulum and 0 of 5 on the hot process in each variant,
against 5 of 5 for NMPC+EKF. There the default falls back to :data:`FALLBACK_ESTIMATOR`
(control-only search from its estimate), and ``describe()["estimator_choice"]`` says why.
``estimator = "colony"`` keeps the colony's own estimate on any plant.

Not a Table 2 parameter, on every plant: the control horizon ``T_c = "auto"``
(:func:`control_horizon`), at most :data:`CONTROL_DIMS` searched inputs, i.e. about a quarter
of Table 2's smallest colony (20 ants); the ``robust_blocked`` variant uses it.
"""

from __future__ import annotations

import math

import numpy as np

from nmpcbench.controllers.linearization import plant_horizon
from nmpcbench.core.model import Plant

T_P_MAX = 16
CONTROL_DIMS = 6
SIGMA_V_FRACTION = 0.05
#: the walk's std per step moves a controlled state at most this many success bands over the
#: horizon (the linearization's step response, :func:`band_sensitivity`)
SIGMA_V_BANDS = 1.0
N_RANGE = (20, 100)
L_MAX = 20
#: the control horizon of every variant on a plant without a Table 2 row (the variants'
#: presets keep ``"full"`` on the paper's problems)
PLANT_T_C = "auto"
W_TE = 10.0
W_CS = 0.1
W_CE = 0.0
W_EE_RATIO = (1.0, 100.0)
#: measurements compared by the colony's innovation (eq. 14: the current one)
COLONY_WINDOW = 1
#: the estimator of the default where the colony's window does not see every state
FALLBACK_ESTIMATOR = "ekf"


def plant_parameters(plant: Plant, dt: float, estimate: bool) -> dict[str, object]:
    """The Table 2 parameters for ``plant`` sampled every ``dt`` (module docstring);
    ``estimate``: whether the colony estimates the state (joint mode)."""
    T_p = min(plant_horizon(plant, dt), T_P_MAX)
    D = (plant.n if estimate else 0) + T_p * plant.nu
    per_band = band_sensitivity(plant, dt, T_p)
    with np.errstate(divide="ignore"):
        walk = np.where(per_band > 0, SIGMA_V_BANDS / np.maximum(per_band, 1e-300), np.inf)
    sigma_v = np.minimum(SIGMA_V_FRACTION * (plant.u_max - plant.u_min), walk)
    C = np.asarray(plant.discretize(dt).H_jac(plant.x_hat0), dtype=float)
    s_y = math.sqrt(max(float(np.trace(C @ plant.P0 @ C.T)), 0.0))
    s_v = math.sqrt(max(float(np.trace(plant.measurement_noise.cov)), 0.0))
    ratio = W_EE_RATIO[1] if s_v == 0 else s_y / s_v
    return {
        "T_p": int(T_p), "N": int(np.clip(2 * D, *N_RANGE)), "l_max": L_MAX,
        "sigma_v": tuple(float(v) for v in sigma_v),
        "w_TE": W_TE, "w_CS": W_CS, "w_CE": W_CE,
        "w_EE": W_TE * float(np.clip(ratio, *W_EE_RATIO)),
    }


def derivation_note(plant: Plant, dt: float) -> str:
    """One line for ``describe()["defaults_source"]`` on a plant without a Table 2 row: where
    the derived values come from, and the horizon's cap where it binds (measured: the cap is
    what a plant needing a longer horizon fails by, module docstring)."""
    h = plant_horizon(plant, dt)
    cap = (f", capped at {T_P_MAX} of the plant's {h}-step horizon: a plant that needs the "
           "longer horizon may fail with these defaults (set T_p or tune)") if h > T_P_MAX else ""
    return (f"derived from the plant (controllers/cacc/defaults.py): T_p = {min(h, T_P_MAX)} "
            f"steps{cap}; sigma_v moves a controlled state at most {SIGMA_V_BANDS:g} success "
            f"band over T_p; T_c = {PLANT_T_C!r}; l_max = {L_MAX}")


def band_sensitivity(plant: Plant, dt: float, T_p: int) -> np.ndarray:
    """Per input (s,): the largest move of a controlled state, in success bands, per unit of
    the input held as a step over ``T_p`` samples of ``dt``: ``max_i max_t |S_t[i, j]| /
    band_i`` with ``S_t = sum_{k<t} A^k B`` the step response of the discrete linearization at
    (x_hat0, u0). 0 where an input moves no controlled state (or the band is infinite)."""
    model = plant.discretize(dt)
    A, B = (np.asarray(J, dtype=float)
            for J in model.F_jac(plant.x_hat0, plant.u0, np.zeros(model.nw))[:2])
    idx = list(plant.reference.indices)
    band = np.broadcast_to(np.asarray(plant.success_band, dtype=float), (len(idx),))
    S, M, worst = np.zeros((plant.n, plant.nu)), B, np.zeros(plant.nu)
    for _ in range(int(T_p)):
        S = S + M
        M = A @ M
        worst = np.maximum(worst, np.max(np.abs(S[idx]) / band[:, None], axis=0))
    return np.where(np.isfinite(worst), worst, 0.0)


def window_rank(plant: Plant, dt: float, window: int = COLONY_WINDOW) -> int:
    """Rank of the observability matrix ``[C; C A; ...; C A^(window-1)]`` of the discrete
    model sampled every ``dt``, linearized at (x_hat0, u0), columns scaled by the plausible
    box's half-widths."""
    model = plant.discretize(dt)
    A = np.asarray(model.F_jac(plant.x_hat0, plant.u0, np.zeros(model.nw))[0], dtype=float)
    C = np.asarray(model.H_jac(plant.x_hat0), dtype=float)
    blocks, M = [], C
    for _ in range(int(window)):
        blocks.append(M)
        M = M @ A
    scale = np.maximum((plant.x_max - plant.x_min) / 2, 1e-300)
    return int(np.linalg.matrix_rank(np.vstack(blocks) * scale))


def colony_estimator(plant: Plant, dt: float) -> tuple[str, str]:
    """(estimator, why) for ``estimator = None`` on a plant without a Table 2 row: the colony
    where its window sees every state (:func:`window_rank` = n), :data:`FALLBACK_ESTIMATOR`
    otherwise (module docstring)."""
    if plant.full_state:
        return "colony", "full state measured: the colony searches the controls only"
    rank = window_rank(plant, dt)
    if rank == plant.n:
        return "colony", (f"the colony's {COLONY_WINDOW}-sample innovation sees all "
                          f"{plant.n} states")
    return FALLBACK_ESTIMATOR, (
        f"fallback: the colony's {COLONY_WINDOW}-sample innovation sees {rank} of {plant.n} "
        f"states (rank of its observability matrix), so its own estimate cannot work; "
        f"{FALLBACK_ESTIMATOR} estimates, the colony searches the controls "
        "(estimator = 'colony' forces the colony's estimate)")


def control_horizon(T_p: int, s: int) -> int:
    """``T_c = "auto"``: the largest control horizon <= ``T_p`` whose searched inputs
    (``T_c s``) number at most :data:`CONTROL_DIMS`, and at least 1 (the quadrotor's
    s = 3: 2 steps; the CSTR's s = 1 with T_p = 10: 6; the cart's T_p = 4: all 4)."""
    return max(1, min(int(T_p), CONTROL_DIMS // max(int(s), 1)))
