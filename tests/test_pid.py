"""PID closed loop on every plant reaches its set point.

Bands: the largest |error| over the last 20 % of the run, over seeds 0-9, was measured (default
tuned gains): CSTR 6.5 min 1.5e-4 and 15 min 3.0e-4 mol/l; cart and spring 16 s 0.034 m;
quadrotor case 1 0.12 deg (deterministic), case 2 5.0 deg (angles measured with a 5.7 deg noise
std). The thresholds below are about twice those, so a real regression fails while seed-to-seed
spread does not.
"""

import numpy as np
import pytest

from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import create_controller, create_plant


def tail_error(run, plant):
    K = run.n_steps
    e = np.abs(run.r - run.x[:, list(plant.reference.indices)]) * plant.reference.report_scale
    return float(np.max(e[int(0.8 * (K + 1)):]))


@pytest.mark.parametrize("name,case,band", [
    ("cstr", "6.5min", 3e-4),
    ("cstr", "15min", 6e-4),
    ("cart_spring", "16s", 0.07),
    ("quadrotor", "case1", 0.25),
    ("quadrotor", "case2", 10.0),
])
def test_pid_settles_within_band(name, case, band):
    plant = create_plant(name, case)
    for seed in range(4):
        run = simulate(plant, create_controller("pid"), seed)
        assert run.status == "ok"
        assert tail_error(run, plant) < band
        assert np.all(run.u >= plant.u_min) and np.all(run.u <= plant.u_max)
        assert run.n_clipped == 0  # the PID clips its own output


def test_paper_gains_are_available_and_differ(cstr):
    tuned = create_controller("pid")
    paper = create_controller("pid", {"gains": "paper"})
    simulate(cstr, tuned, 0, duration=0.1)
    simulate(cstr, paper, 0, duration=0.1)
    assert paper.kp[0] == pytest.approx(274.3) and paper.ki[0] == pytest.approx(426.8)
    assert tuned.kp[0] != paper.kp[0]


def test_cstr_pid_feeds_back_the_ekf_estimate(cstr):
    run = simulate(cstr, create_controller("pid"), 0)
    # C is not measured: the estimate starts at x_hat0 and converges to the truth
    assert run.x_hat[0, 0] != pytest.approx(run.x[0, 0], abs=1e-3)
    assert np.max(np.abs(run.x_hat[-20:, 0] - run.x[-21:-1, 0])) < 2e-3
    # the PID acts on the estimate: moving only the initial estimate x_hat0 (the true plant,
    # noise and seed unchanged) moves its first input; fed the true state it does not
    other = cstr.with_overrides(x_hat0=cstr.x_hat0 + np.array([0.01, 0.0]))
    u_ekf = [simulate(p, create_controller("pid"), 0).u[0, 0] for p in (cstr, other)]
    u_true = [simulate(p, create_controller("pid", {"estimator": "true"}), 0).u[0, 0]
              for p in (cstr, other)]
    assert abs(u_ekf[0] - u_ekf[1]) > 1e-3
    assert u_true[0] == u_true[1]


def test_anti_windup_limits_integral_under_saturation(cart):
    plant = create_plant("cart_spring", "16s", u_max=[0.5], u_min=[-0.5], u0=[0.0])
    clamp = simulate(plant, create_controller("pid", {"estimator": "true"}), 0)
    free = simulate(plant, create_controller("pid", {"estimator": "true",
                                                     "anti_windup": "none"}), 0)
    from nmpcbench.core.metrics import evaluate

    assert evaluate(clamp)["ISE"] < evaluate(free)["ISE"]
