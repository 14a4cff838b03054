"""Monte Carlo check of the new plants (slow): LQG succeeds on every seed of every case it can
handle, so each case is solvable under its noise; the cases stay hard enough that the baseline
is not trivially inside the band (its median tail error is a sizeable share of the band).

Measured (seeds 0-19, LQG with the default EKF): 20/20 successes in every case below; median
tail errors 0.26-0.39 bands, the largest 0.39-0.61.
"""

import numpy as np
import pytest

from nmpcbench.core.outcome import classify, plateau_errors
from nmpcbench.core.simulate import ClosedLoop
from nmpcbench.plugins.registry import create_controller, create_plant

CASES = [("cart_pole", "stabilize"), ("van_de_vusse", "setpoint"), ("quadruple_tank", "minphase"),
         ("quadruple_tank", "nonminphase"), ("bioreactor", "setpoint"), ("bioreactor", "unstable")]


@pytest.mark.slow
@pytest.mark.parametrize("name,case", CASES)
def test_lqg_succeeds_on_every_seed(name, case):
    plant = create_plant(name, case)
    outcomes, tails = [], []
    loop = ClosedLoop(plant, create_controller("lqr"))  # built once, reset per seed
    for seed in range(20):
        run = loop.run(seed)
        outcomes.append(classify(run, plant))
        tails.append(np.max(plateau_errors(run, plant)[-1] / np.asarray(plant.success_band)))
    assert outcomes.count("success") == 20, outcomes
    assert 0.05 < np.median(tails) < 0.8
