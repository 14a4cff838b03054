"""The cart-and-spring lower bound (studies/analysis/cart_lower_bound.py) as a proof: its
premises hold, the input-independent part is the closed form 2^2 + 2.68^2, and no admissible
input sequence simulated with the plant's own discrete model (not the script's step) beats it."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from nmpcbench.plugins.registry import create_plant

SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "analysis" / "cart_lower_bound.py"


@pytest.fixture(scope="module")
def script():
    spec = importlib.util.spec_from_file_location("cart_lower_bound", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_input_independent_part_is_the_closed_form(script):
    r = script.proof(6.0, 30.0, n_random=500)
    assert r["input_independent_ISE"] == pytest.approx(2.0**2 + (2.0 + 0.4 * 1.7) ** 2, abs=1e-12)
    # at 30 N the envelope leaves x1 >= 1 after k = 1: only the two fixed samples remain
    assert r["samples_used"] == [0, 1]
    assert r["bound"]["ISE"] == pytest.approx(11.1824, abs=1e-12)
    assert r["premises_hold"]


def test_no_admissible_input_beats_the_envelope_bound(script):
    r = script.proof(6.0, 4.5, n_random=500)
    assert r["premises_hold"] and r["a"] >= 0 and r["min_slope_of_g_on_1_4"] >= 0
    model = create_plant("cart_spring", "6s").discretize()
    rng = np.random.default_rng(20_000)
    n, K = 300, 15
    X = np.repeat(np.array([[2.0, 1.7]]), n, axis=0)
    ise = X[:, 0] ** 2
    for _ in range(K):  # uniform and bang-bang sequences, the plant's own Euler map, no noise
        u = np.where(rng.random(n) < 0.5, rng.uniform(-4.5, 4.5, n),
                     4.5 * np.sign(rng.standard_normal(n)))
        X = model.step_batch(X, u[:, None])
        ise += X[:, 0] ** 2
    assert np.min(ise) >= r["bound"]["ISE"] - 1e-9
    # u = -4.5 N throughout is the lower envelope itself: its ISE over samples 0-4 is the bound
    x, first = np.array([2.0, 1.7]), [4.0]
    for _ in range(4):
        x = model.step(x, np.array([-4.5]))
        first.append(x[0] ** 2)
    assert sum(first) == pytest.approx(r["bound"]["ISE"], rel=1e-12)
