"""The multi-stage NMPC of studies/dompc_cstr.toml against do-mpc's own robust MPC on its CSTR
example, in closed loop under do-mpc's mismatch case (alpha = 0.95, beta = 1.1). Skipped where
do-mpc is not installed (``pip install -e '.[bench]'``); slow (two robust MPCs, ~1 min).

The loops are benchmarks/bench_dompc_cstr.py's. With do-mpc predicting by our RK4 model the
two differ by the formulation (do-mpc constrains T on x_0..x_{N-1}, we on x_1..x_N) and the
solvers; with its Radau collocation (the example as shipped) also by the prediction model,
whose one-step error against CVODES is up to ~6e-3 K here (ours: 2e-4 K). The tolerances
below are the differences measured over 50 steps (6.5e-5 / 1.3e-4 mol/l, 0.065 / 0.10 K),
with a margin of about 2: not the solvers' tolerance. Most of that difference is do-mpc's
IPOPT stopping short of its flat optimum in Q_K at its default settings: with its tolerance at
1e-12 and our collocation model of its scheme the loops agree to 3.6e-6 mol/l and 0.004 K
(the last test)."""

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    pytest.importorskip("do_mpc")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_dompc_cstr as bench

from nmpcbench.study.load import load_study

STEPS = 25  # past the temperature's peak (step ~20)


@pytest.mark.slow
@pytest.mark.parametrize("dompc_model, tol_cB, tol_T", [("rk4", 1.5e-4, 0.13),
                                                         ("collocation", 3e-4, 0.2)])
def test_multistage_follows_dompc_robust_mpc(dompc_model, tol_cB, tol_T):
    spec = next(c for c in load_study(bench.STUDY, build=False).controllers
                if "robust" in c.params)
    r = bench.compare(spec.label, dict(spec.params), dict(spec.model), True, "mismatch",
                      STEPS, None, dompc_model)
    d = r["max_abs_diff"]
    assert d["cB"] < tol_cB and d["T"] < tol_T, d
    assert r["steps_above_140"] == {"do-mpc": 0, "ours": 0}
    x_d, x_o = (np.array(r["trajectories"][k]) for k in ("x_dompc", "x_ours"))
    assert abs(x_d[:, 2].max() - x_o[:, 2].max()) < tol_T


@pytest.mark.slow
def test_multistage_matches_dompc_to_solver_tolerance_with_the_same_collocation():
    """Our Radau-2 collocation model (do-mpc's scheme) on our side and do-mpc's IPOPT at tol
    1e-12 (its defaults stop short in the flat Q_K direction; bench_dompc_cstr.py
    --dompc-tol): the loops then agree to 3.6e-6 mol/l and 0.004 K over 50 steps (measured),
    asserted here with a margin of about 3 on 25."""
    spec = next(c for c in load_study(bench.STUDY, build=False).controllers
                if "robust" in c.params)
    model = {"method": "collocation", "substeps": 1, "degree": 2, "scheme": "radau"}
    r = bench.compare(spec.label, dict(spec.params), model, True, "mismatch", STEPS, None,
                      "collocation", 1e-12)
    d = r["max_abs_diff"]
    assert d["cB"] < 1e-5 and d["T"] < 0.012, d
    assert r["steps_above_140"] == {"do-mpc": 0, "ours": 0}
