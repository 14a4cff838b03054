"""Van de Vusse CSTR: four states, two inputs (Chen, Kremling and Allgöwer 1995; Klatt and
Engell 1998).

The benchmark CSTR of Chen et al. (1995, "Nonlinear predictive control of a benchmark CSTR",
Proc. 3rd ECC, Rome, 3247-3252) and Klatt and Engell (1998, "Gain-scheduling trajectory control
of a continuous stirred tank reactor", Comput. Chem. Eng. 22(4-5), 491-502): the Van de Vusse
reactions A -> B -> C, 2 A -> D in a jacketed tank; B is the product.

States x = (cA, cB, T, TK): concentrations of A and B in mol/l, reactor and jacket temperature
in degrees C (the source's unit; the Arrhenius terms use T + 273.15). Inputs u = (F/V, Q_K):
the feed flow normalized by the reactor volume in 1/h, and the heat removed by the jacket in
kJ/h (negative: cooling). Time in hours.

    dcA/dt = F/V (cA0 - cA) - k1(T) cA - k3(T) cA^2
    dcB/dt = -F/V cB + k1(T) cA - k2(T) cB
    dT/dt  = F/V (T0 - T) - (k1 cA dH_AB + k2 cB dH_BC + k3 cA^2 dH_AD) / (rho Cp)
             + kw AR / (rho Cp VR) (TK - T)
    dTK/dt = (Q_K + kw AR (T - TK)) / (mK CPK)
    ki(T)  = ki0 exp(Ei / (T + 273.15))

Parameters (:class:`VanDeVusseParams`) as usually quoted from the model table of Chen et al.
(1995), also used by Klatt and Engell (1998); we did not have the papers' text at hand, and the
steady-state check below is what confirms the values: k10 = k20 = 1.287e12 1/h, k30 = 9.043e9
l/(mol h), E1 = E2 = -9758.3 K, E3 = -8560 K, dH_AB = 4.2, dH_BC = -11.0, dH_AD = -41.85
kJ/mol, rho = 0.9342 kg/l, Cp = 3.01 kJ/(kg K), kw = 4032 kJ/(h m^2 K), AR = 0.215 m^2,
VR = 10 l, mK = 5 kg, CPK = 2.0 kJ/(kg K), cA0 = 5.1 mol/l, T0 = 104.9 C. With them the
classic operating point of the source, F/V = 14.19 1/h and Q_K = -1113.5 kJ/h, has the steady
state cA = 2.14 mol/l, cB = 1.09 mol/l, T = 114.2 C, TK = 112.9 C (reproduced to the printed
digits: :func:`steady_state`, tested). That point lies next to the maximum of the steady-state
cB (1.093 mol/l), where the steady-state gain from F/V to cB changes sign: the reason the
benchmark is hard for linear control. The (cB, T) set points below the maximum that we tried
each have two steady-state inputs, a low-flow and a high-flow one.

Controlled and measured: cB (an online analyser) and T (a thermometer); cA and TK are estimated.

Choices the sources leave open or that we could not check there (documented, overridable):

- Input bounds 5 <= F/V <= 35 1/h and -8500 <= Q_K <= 0 kJ/h: the ranges usually quoted with
  this benchmark (do-mpc's Van de Vusse example uses the same Q_K range); we did not have the
  sources' text to confirm them. The steady states over that box span cB = 0.06 .. 1.09 mol/l
  and T = 46 .. 119 C.
- Sampling time dt = 20 s = 1/180 h, Euler (the simulated plant and every controller's model):
  the Jacobian at the operating point has eigenvalues -118, -37, -21 and -14 1/h (the fastest
  is the jacket, 30 s); Euler at 20 s is stable there (lambda dt = -0.65) and keeps every steady
  state exactly. It follows the open-loop step response from the classic point to the inputs
  of the set point within 0.009 mol/l in cB (10 % of its change) and 0.09 K in T of an
  accurate integration: the discrete plant is the benchmark, close to but not the ODE. NMPC's
  default horizon of 10 steps covers 200 s, about the slowest time constant (260 s).
- Case ``setpoint`` (0.5 h): start at the classic steady state, where the steady-state gain
  from F/V to cB changes sign; the set point (cB, T) is (1.0 mol/l, 110 C) from t = 0
  (parameters ``cB_ref``, ``T_ref``), reachable on both input branches (F/V = 6.0 or 20.8 1/h).
  A case going the other way, to the classic point, is not offered: the set point lies 0.003
  mol/l below the maximum cB, where the gain nearly vanishes and the response from F/V to cB is
  inverse; even NMPC with the true state and a 90-step (0.5 h) horizon had not reached the
  band after 1 h, so it would not be a fair benchmark. One set point per case: a staircase lets
  a controller that previews the reference (NMPC sees r(k+1..k+N)) leave the band just before
  each switch, which the success test (the last quarter of every plateau) counts as a failure.
- Noise: process noise on all four balances, intensities sigma_w = (0.01, 0.01) (mol/l)/sqrt(h)
  and (0.1, 0.1) K/sqrt(h); measurement noise sigma_v = 0.005 mol/l on cB and 0.1 K on T.
- Initial estimate: the true initial state with the unmeasured cA 0.14 mol/l too low; std
  (0.2, 0.02 mol/l, 0.5, 1 K).
- Success: |cB - cB_ref| <= 0.01 mol/l and |T - T_ref| <= 0.5 K over the last quarter of each
  plateau. The criteria (ISE, ...) sum the errors of both variables; each is divided by its
  band first (``report_scale``), so both weigh alike and the criteria are unit-free.
- Plausible box: cA, cB in [0, 6] mol/l (both stay below cA0 = 5.1 from any state that starts
  there), T and TK in [20, 180] C.

Parameters ``alpha`` and ``beta`` (1 by default: the model above) are do-mpc's uncertain
parameters of this reactor: ``k3 = k30 exp(alpha E3 / T)``, ``k1 = beta k10 exp(E1 / T)``, so
that a study can give them model mismatch or a multi-stage NMPC's scenario tree.

Case ``dompc`` (0.25 h, 50 steps): do-mpc's ``examples/CSTR`` (do-mpc 5.1.x: its
``template_model.py``, ``template_mpc.py``, ``template_simulator.py`` and ``main.py``), whose
model equals this one with T0 = 130 C and VR = 10.01 l (``DOMPC_PARAMS``; the other parameters
are the table above; its cA0 = (5.7 + 4.5) / 2 = 5.1). From there: dt = t_step = 0.005 h,
x0 = (0.8 mol/l, 0.5 mol/l, 134.14 C, 130 C), the input before t = 0 u0 = (0, 0) (do-mpc's
default ``u0``; outside the F/V bound, history only), F/V in [5, 100] 1/h and Q_K in [-8500, 0]
kJ/h, cB the only controlled variable (set point 0.6 mol/l: do-mpc's cost (cB - 0.6)^2), no
noise and the true state (do-mpc's simulator has no noise, its estimator is state feedback).
Its constraints are do-mpc's: hard cA, cB in [0.1, 2] mol/l, T >= 50 C, TK in [50, 140] C
(do-mpc's hard bounds of the OCP; hard here too, so a run that violates one fails) and the
soft T <= 140 C, with scale 1 K so that NMPC's ``constraint_weight = 100`` is do-mpc's
``penalty_term_cons = 1e2`` per K and step. The true plant integrates with RK4 in 8 substeps
(do-mpc's simulator: CVODES at 1e-10; RK4 at 8 substeps is within 1e-5 K of it per step here).
Success band on cB: 0.006 mol/l, 1 % of the set point (our choice; do-mpc has none).
``studies/dompc_cstr.toml`` runs do-mpc's OCP on this case, nominal and multi-stage.

Natural constraints (``CONSTRAINTS``, the plant's ``constraints``; our choices):
hard: T and TK in [50, 140] C (the safe range of the jacketed reactor, as in do-mpc's example
of this benchmark); soft: T in [100, 125] C, the window around the operating points of both
plateaus where a controller should keep the reactor.

Objectives a controller may select instead of tracking (``OBJECTIVES``; ``objective =
"economic"`` in a study): ``economic`` maximizes the production of B per reactor volume,
``F/V cB`` in mol/(l h), i.e. the stage cost ``-F_V * cB`` (expression symbols:
:mod:`nmpcbench.core.expressions`). Its optimum over the input box runs at a high flow and
a hot reactor, so the temperature constraints decide where it settles.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from nmpcbench.core.constraints import Constraint
from nmpcbench.core.errors import ConfigError
from nmpcbench.core.model import Plant, Signal
from nmpcbench.core.noise import NoiseModel
from nmpcbench.core.objective import Objective
from nmpcbench.core.reference import Reference
from nmpcbench.plugins.params import build
from nmpcbench.plugins.registry import PlantEntry

#: the classic operating point of Chen et al. (1995): inputs (F/V in 1/h, Q_K in kJ/h) and the
#: steady state they print (mol/l, mol/l, C, C)
CLASSIC_INPUT = (14.19, -1113.5)
CLASSIC_STATE = (2.14, 1.09, 114.2, 112.9)
#: success band (cB in mol/l, T in K); the criteria count errors in these units
BAND = (0.01, 0.5)


@dataclass(frozen=True)
class VanDeVusseParams:
    """The model table of Chen et al. (1995), our noise levels and set points."""

    k10: float = 1.287e12  # 1/h, A -> B
    k20: float = 1.287e12  # 1/h, B -> C
    k30: float = 9.043e9  # l/(mol h), 2 A -> D
    E1: float = -9758.3  # activation energy over R (negative, as in the source), K
    E2: float = -9758.3  # K
    E3: float = -8560.0  # K
    dH_AB: float = 4.2  # reaction enthalpies, kJ/mol
    dH_BC: float = -11.0
    dH_AD: float = -41.85
    rho: float = 0.9342  # kg/l
    Cp: float = 3.01  # kJ/(kg K)
    kw: float = 4032.0  # jacket heat transfer coefficient, kJ/(h m^2 K)
    AR: float = 0.215  # jacket area, m^2
    VR: float = 10.0  # reactor volume, l
    mK: float = 5.0  # coolant mass, kg
    CPK: float = 2.0  # coolant heat capacity, kJ/(kg K)
    cA0: float = 5.1  # feed concentration of A, mol/l
    T0: float = 104.9  # feed temperature, C
    sigma_w_c: float = 0.01  # process noise on the concentration balances, (mol/l)/sqrt(h)
    sigma_w_T: float = 0.1  # process noise on the heat balances, K/sqrt(h)
    sigma_v_cB: float = 0.005  # measurement noise on cB, mol/l
    sigma_v_T: float = 0.1  # measurement noise on T, K
    cB_ref: float = 1.0  # set point, mol/l
    T_ref: float = 110.0  # set point, C
    alpha: float = 1.0  # factor on E3 (do-mpc's uncertain alpha), 1
    beta: float = 1.0  # factor on k10 (do-mpc's uncertain beta), 1


#: do-mpc's ``examples/CSTR`` (v5.1.x, ``template_model.py``): the parameters in which it differs
#: from :class:`VanDeVusseParams`' defaults; no noise (its simulator has none), its set point
DOMPC_PARAMS = {"T0": 130.0, "VR": 10.01, "sigma_w_c": 0.0, "sigma_w_T": 0.0,
                "sigma_v_cB": 0.0, "sigma_v_T": 0.0, "cB_ref": 0.6}
#: do-mpc's initial state (``main.py``: mol/l, mol/l, C, C), its input before t = 0 (``mpc.u0``,
#: do-mpc's default 0: history, outside the F/V bound) and its sampling time (``t_step``, h)
DOMPC_X0 = (0.8, 0.5, 134.14, 130.0)
DOMPC_U0 = (0.0, 0.0)
DOMPC_DT = 0.005
#: success band on cB in the do-mpc case (mol/l): 1 % of its set point
DOMPC_BAND = (0.006,)


CASES = {"setpoint": "0.5 h: (cB, T) from the classic steady state to (1.0 mol/l, 110 C)",
         "dompc": "0.25 h: do-mpc's examples/CSTR (T0 = 130 C, VR = 10.01 l, cB to 0.6 mol/l, "
                  "soft T <= 140 C, no noise)"}

OBJECTIVES = {
    "economic": Objective(stage="-F_V * cB", name="economic",
                          description="maximize the production of B, F/V cB in mol/(l h)"),
}

CONSTRAINTS = {
    "setpoint": (
        Constraint("T", 50.0, 140.0, "hard", unit="C",
                   reason="safe range of the reactor (our choice)"),
        Constraint("TK", 50.0, 140.0, "hard", unit="C",
                   reason="safe range of the jacket (our choice)"),
        Constraint("T", 100.0, 125.0, "soft", unit="C",
                   reason="operating window around the set points"),
    ),
    # do-mpc's template_mpc.py: its hard bounds (cA, cB in [0.1, 2] mol/l, T >= 50 C, TK in
    # [50, 140] C) and its soft T <= 140 C (set_nl_cons, penalty_term_cons = 1e2 per K and
    # step); scale 1 K, so that NMPC's constraint_weight is do-mpc's penalty per K
    "dompc": (
        Constraint("cA", 0.1, 2.0, "hard", unit="mol/l", reason="do-mpc's bound"),
        Constraint("cB", 0.1, 2.0, "hard", unit="mol/l", reason="do-mpc's bound"),
        Constraint("T", lower=50.0, kind="hard", unit="C", reason="do-mpc's bound"),
        Constraint("TK", 50.0, 140.0, "hard", unit="C", reason="do-mpc's bound"),
        Constraint("T", upper=140.0, kind="soft", unit="C", scale=1.0,
                   reason="do-mpc's soft constraint (penalty 1e2 per K)"),
    ),
}


#: the signals of every case (states, inputs, measured outputs), in their units
STATES = (Signal("cA", "mol/l", "concentration of A"),
          Signal("cB", "mol/l", "concentration of B (product)"),
          Signal("T", "C", "reactor temperature"),
          Signal("TK", "C", "jacket temperature"))
INPUTS = (Signal("F/V", "1/h", "normalized feed flow"),
          Signal("Q_K", "kJ/h", "heat removed by the jacket"))
OUTPUTS = (Signal("cB_meas", "mol/l", "measured cB"),
           Signal("T_meas", "C", "measured reactor temperature"))


def _drift(x, u, p: VanDeVusseParams):
    cA, cB, T, TK = x[0], x[1], x[2], x[3]
    FV, QK = u[0], u[1]
    TKelvin = T + 273.15
    k1 = p.beta * p.k10 * ca.exp(p.E1 / TKelvin)
    k2 = p.k20 * ca.exp(p.E2 / TKelvin)
    k3 = p.k30 * ca.exp(p.alpha * p.E3 / TKelvin)
    heat = k1 * cA * p.dH_AB + k2 * cB * p.dH_BC + k3 * cA**2 * p.dH_AD
    return ca.vertcat(
        FV * (p.cA0 - cA) - k1 * cA - k3 * cA**2,
        -FV * cB + k1 * cA - k2 * cB,
        FV * (p.T0 - T) - heat / (p.rho * p.Cp) + p.kw * p.AR / (p.rho * p.Cp * p.VR) * (TK - T),
        (QK + p.kw * p.AR * (T - TK)) / (p.mK * p.CPK),
    )


def make(case: str = "setpoint", noise: str = "gaussian", **params) -> Plant:
    if case == "dompc":
        params = {**DOMPC_PARAMS, **params}
    p = build(VanDeVusseParams, params, "plant 'van_de_vusse'")
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    f = ca.Function("f_vdv", [x, u], [_drift(x, u, p)], ["x", "u"], ["xdot"])
    h = ca.Function("h_vdv", [x], [x[[1, 2]]], ["x"], ["y"])
    if case == "dompc":
        return _dompc(p, f, h, noise)
    x0 = steady_state(CLASSIC_INPUT, p)
    ref = Reference.constant((1, 2), (p.cB_ref, p.T_ref), report_scale=(1 / BAND[0], 1 / BAND[1]),
                             report_unit="success bands")
    return Plant(
        name="van_de_vusse", case=case, problem_id="van_de_vusse",
        description="Van de Vusse CSTR: cB and T controlled and measured with F/V and Q_K",
        states=STATES, inputs=INPUTS, outputs=OUTPUTS, f=f, h=h, G=np.eye(4),
        process_noise=NoiseModel(noise, (p.sigma_w_c,) * 2 + (p.sigma_w_T,) * 2),
        measurement_noise=NoiseModel(noise, (p.sigma_v_cB, p.sigma_v_T)),
        u_min=[5.0, -8500.0], u_max=[35.0, 0.0],
        x_min=[0.0, 0.0, 20.0, 20.0], x_max=[6.0, 6.0, 180.0, 180.0],
        dt=1.0 / 180.0, duration=0.5, x0=x0, u0=list(CLASSIC_INPUT),
        x_hat0=x0 - np.array([0.14, 0.0, 0.0, 0.0]), P0=[0.2**2, 0.02**2, 0.5**2, 1.0],
        reference=ref, time_unit="h", params=asdict(p),
        constraints=CONSTRAINTS[case], success_band=BAND, objectives=dict(OBJECTIVES),
    )


def _dompc(p: VanDeVusseParams, f: ca.Function, h: ca.Function, noise: str) -> Plant:
    """Case ``dompc``: do-mpc's ``examples/CSTR`` (module docstring), cB tracked alone."""
    ref = Reference.constant((1,), (p.cB_ref,), report_scale=(1 / DOMPC_BAND[0],),
                             report_unit="success bands")
    return Plant(
        name="van_de_vusse", case="dompc", problem_id="van_de_vusse",
        description="Van de Vusse CSTR as do-mpc's examples/CSTR: cB to 0.6 mol/l, soft T <= 140 C",
        states=STATES, inputs=INPUTS, outputs=OUTPUTS, f=f, h=h, G=np.eye(4),
        process_noise=NoiseModel(noise, (p.sigma_w_c,) * 2 + (p.sigma_w_T,) * 2),
        measurement_noise=NoiseModel(noise, (p.sigma_v_cB, p.sigma_v_T)),
        u_min=[5.0, -8500.0], u_max=[100.0, 0.0],
        x_min=[0.0, 0.0, 20.0, 20.0], x_max=[6.0, 6.0, 180.0, 180.0],
        dt=DOMPC_DT, duration=50 * DOMPC_DT, x0=DOMPC_X0, u0=DOMPC_U0,
        x_hat0=DOMPC_X0, P0=[0.1**2, 0.01**2, 0.5**2, 0.5**2],
        reference=ref, time_unit="h", params=asdict(p), true_method="rk4", true_substeps=8,
        constraints=CONSTRAINTS["dompc"], success_band=DOMPC_BAND,
    )


def steady_state(u, p: VanDeVusseParams | None = None, guess=CLASSIC_STATE) -> np.ndarray:
    """Steady state (cA, cB in mol/l, T, TK in C) for constant inputs u = (F/V, Q_K)."""
    from scipy.optimize import fsolve

    p = VanDeVusseParams() if p is None else p
    x = ca.SX.sym("x", 4)
    g = ca.Function("g", [x], [_drift(x, ca.DM(np.asarray(u, float)), p)])
    jac = ca.Function("J", [x], [ca.jacobian(g(x), x)])
    sol, _, ok, msg = fsolve(lambda z: np.asarray(g(z)).ravel(), np.asarray(guess, float),
                             fprime=lambda z: np.asarray(jac(z)), xtol=1e-13, full_output=True)
    if ok != 1:
        raise ConfigError(f"van_de_vusse.steady_state({list(u)}): no steady state found ({msg})")
    return sol


ENTRY = PlantEntry(
    name="van_de_vusse", make=make, cases=CASES,
    summary="Van de Vusse CSTR (Chen et al. 1995): 4 states, F/V and Q_K, cB and T, dt 20 s",
)
