"""Plants written for the tests only (never shipped, never registered): what a user brings, on
which every controller's defaults must work or say they don't.

Each is open-loop unstable or lightly damped, has an unmeasured state and a saturating input:

- :func:`oscillator`: a lightly damped mass and spring, position measured, velocity not,
  |u| <= 2 (so small that LQR's unfitted gain saturates into a limit cycle);
- :func:`inverted_pendulum`: a pendulum held near upright, angle measured, |u| <= 4 N m against
  a gravity torque of 2.9 N m at the start;
- :func:`hot_process`: an open-loop unstable temperature around 1000 K cooled through an
  actuator lag whose state (the heat flow, ~500 kW) is not measured: states of order 1e3.

``TESTONLY`` maps their names to the builders.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import nmpcbench as nb


def oscillator(noise: str = "gaussian") -> nb.Plant:
    """Lightly damped oscillator, position measured, velocity not.

    States x = (p, v): position in m, velocity in m/s; input u: force per mass in m/s^2;
    time in s.

        dp/dt = v
        dv/dt = -w0^2 p - 2 zeta w0 v + u + w

    with w0 = 2 rad/s and zeta = 0.05 (open-loop poles -0.1 +- 2.0j /s). Measured: p (std
    0.01 m); process noise intensity 0.01 on v. Input |u| <= 2; the set point p = 0.3 m needs
    u_ss = w0^2 0.3 = 1.2. The run starts at p = -1 m at rest (estimate -0.9 m), dt =
    0.1 s, 12 s. Success: |p - 0.3| <= 0.03 m over the last quarter; plausible box |p| <= 3 m,
    |v| <= 10 m/s.
    """
    w0, zeta = 2.0, 0.05
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], -w0**2 * x[0] - 2 * zeta * w0 * x[1]
                                             + u[0])])
    h = ca.Function("h", [x], [x[0]])
    return nb.Plant(
        name="oscillator", case="default", problem_id="oscillator",
        description="lightly damped oscillator to p = 0.3 m, velocity not measured",
        states=(nb.Signal("p", "m"), nb.Signal("v", "m/s")),
        inputs=(nb.Signal("u", "m/s^2"),), outputs=(nb.Signal("p_meas", "m"),),
        f=f, h=h, G=np.array([[0.0], [1.0]]), process_noise=nb.NoiseModel(noise, (0.01,)),
        measurement_noise=nb.NoiseModel(noise, (0.01,)), u_min=[-2.0], u_max=[2.0],
        x_min=[-3.0, -10.0], x_max=[3.0, 10.0], dt=0.1, duration=12.0,
        x0=[-1.0, 0.0], u0=[0.0], x_hat0=[-0.9, 0.0], P0=[0.01, 0.04], time_unit="s",
        reference=nb.Reference.constant((0,), 0.3, report_unit="m"), success_band=(0.03,))


def inverted_pendulum(noise: str = "gaussian") -> nb.Plant:
    """Inverted pendulum with a saturating torque, angle measured, rate not.

    States x = (theta, omega): angle from upright in rad, rate in rad/s; input u: torque in
    N m (m l^2 = 1 kg m^2); time in s.

        dtheta/dt = omega
        domega/dt = 9.81 sin(theta) - 0.2 omega + u + w

    Upright is open-loop unstable (poles about +3.03 and -3.23 /s at theta = 0.05 rad). The run
    starts at theta = 0.3 rad at rest (estimate 0.25 rad), where gravity pulls with 2.9 N m
    against |u| <= 4 N m: a gain that asks for more saturates and can lose the pendulum. Set
    point theta = 0.05 rad (steady torque -0.49 N m); dt = 0.05 s, 5 s. Measured: theta (std
    0.01 rad); process noise intensity 0.01 on omega. Success: |theta - 0.05| <= 0.02 rad over
    the last quarter; plausible box |theta| <= pi/2 rad, |omega| <= 10 rad/s.
    """
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    f = ca.Function("f", [x, u], [ca.vertcat(x[1], 9.81 * ca.sin(x[0]) - 0.2 * x[1] + u[0])])
    h = ca.Function("h", [x], [x[0]])
    return nb.Plant(
        name="inverted_pendulum", case="default", problem_id="inverted_pendulum",
        description="inverted pendulum to 0.05 rad, |u| <= 4 N m, rate not measured",
        states=(nb.Signal("theta", "rad"), nb.Signal("omega", "rad/s")),
        inputs=(nb.Signal("torque", "N m"),), outputs=(nb.Signal("theta_meas", "rad"),),
        f=f, h=h, G=np.array([[0.0], [1.0]]), process_noise=nb.NoiseModel(noise, (0.01,)),
        measurement_noise=nb.NoiseModel(noise, (0.01,)), u_min=[-4.0], u_max=[4.0],
        x_min=[-np.pi / 2, -10.0], x_max=[np.pi / 2, 10.0], dt=0.05, duration=5.0,
        x0=[0.3, 0.0], u0=[0.0], x_hat0=[0.25, 0.0], P0=[0.01, 0.04], time_unit="s",
        reference=nb.Reference.constant((0,), 0.05, report_unit="rad"), success_band=(0.02,))


def hot_process(noise: str = "gaussian") -> nb.Plant:
    """Open-loop unstable temperature, cooled through an actuator lag; states ~1e3.

    States x = (T, q): temperature in K, cooling heat flow in kW (not measured); input u: the
    commanded cooling in kW; time in s.

        dT/dt = 0.1 (T - 1000) + 1e-4 (T - 1000)^2 - 0.2 (q - 500) + w
        dq/dt = (u - q) / 2

    Open-loop poles about +0.104 and -0.5 /s at the set point T = 1020 K (steady cooling
    q = u = 510.4 kW). Input 300 <= u <= 700 kW. The run starts at T = 985 K, q = u0 = 500 kW
    (estimate T = 990 K, q = 500 kW), drifting away from 1000 K; dt = 0.5 s, 40 s. Measured: T
    (std 0.5 K); process noise intensity 0.5 on T. Success: |T - 1020| <= 2 K over the last
    quarter; plausible box 800..1200 K, 0..1000 kW.
    """
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    dT = x[0] - 1000.0
    f = ca.Function("f", [x, u], [ca.vertcat(0.1 * dT + 1e-4 * dT**2 - 0.2 * (x[1] - 500.0),
                                             (u[0] - x[1]) / 2.0)])
    h = ca.Function("h", [x], [x[0]])
    return nb.Plant(
        name="hot_process", case="default", problem_id="hot_process",
        description="open-loop unstable temperature at 1020 K, heat flow not measured",
        states=(nb.Signal("T", "K"), nb.Signal("q", "kW")),
        inputs=(nb.Signal("u", "kW"),), outputs=(nb.Signal("T_meas", "K"),),
        f=f, h=h, G=np.array([[1.0], [0.0]]), process_noise=nb.NoiseModel(noise, (0.5,)),
        measurement_noise=nb.NoiseModel(noise, (0.5,)), u_min=[300.0], u_max=[700.0],
        x_min=[800.0, 0.0], x_max=[1200.0, 1000.0], dt=0.5, duration=40.0,
        x0=[985.0, 500.0], u0=[500.0], x_hat0=[990.0, 500.0], P0=[25.0, 100.0],
        time_unit="s", reference=nb.Reference.constant((0,), 1020.0, report_unit="K"),
        success_band=(2.0,))


TESTONLY = {"oscillator": oscillator, "inverted_pendulum": inverted_pendulum,
            "hot_process": hot_process}
