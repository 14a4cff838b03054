"""Build once, run many: a reused closed loop gives the run of a freshly built one, bit for bit,
for every shipped controller and estimator; the runner's cache is per thread."""

import json
import threading
from dataclasses import dataclass

import numpy as np
import pytest

from nmpcbench.core.simulate import ClosedLoop, simulate
from nmpcbench.plugins import registry
from nmpcbench.plugins.registry import create_controller, create_plant, register_controller
from nmpcbench.study.runner import clear_loop_cache, closed_loop, execute
from nmpcbench.study.runspec import FrozenMap, PlantSpec, RunSpec

#: (plant, case, duration in the plant's time unit, controller, params): every shipped
#: controller (both CACC variants and both inner loops) and every estimator, on short runs
CELLS = [
    ("cstr", "6.5min", 1.0, "cacc", {}),
    ("cstr", "6.5min", 1.0, "cacc", {"variant": "robust"}),
    ("cstr", "6.5min", 1.0, "cacc", {"variant": "robust", "inner_loop": "numpy"}),
    ("quadrotor", "case1", 0.3, "cacc", {}),
    ("quadrotor", "case2", 0.3, "cacc", {"variant": "robust"}),
    ("cstr", "6.5min", 1.0, "nmpc", {}),
    ("cstr", "6.5min", 1.0, "nmpc", {"estimator": "ukf"}),
    ("cstr", "6.5min", 1.0, "nmpc", {"estimator": "pf", "estimator_params":
                                     {"n_particles": 100}}),
    ("cstr", "6.5min", 1.0, "nmpc", {"estimator": "true"}),
    ("cstr", "6.5min", 1.0, "nmpc", {"estimator": "mhe", "estimator_params": {"window": 5}}),
    ("cstr", "6.5min", 1.0, "nmpc", {"warm_start": "none", "max_iter": 3}),
    ("van_de_vusse", "dompc", 0.04, "nmpc", {"estimator": "true", "horizon": 6, "robust": {
        "parameters": {"alpha": [1.0, 0.95], "beta": [1.0, 1.1]}, "horizon": 2}}),
    ("cstr", "6.5min", 1.0, "mppi", {"samples": 50}),
    ("quadrotor", "case2", 0.3, "mppi", {"samples": 30, "stabilizer": True}),
    ("cstr", "6.5min", 1.0, "pfmpc", {"particles": 50}),
    ("cart_spring", "6s", 2.0, "pfmpc", {"particles": 50, "x0": "mean"}),
    ("cstr", "6.5min", 1.0, "pid", {}),
    ("cstr", "6.5min", 1.0, "pid", {"estimator": "ukf"}),
    ("cstr", "6.5min", 1.0, "pid", {"estimator": "pf", "estimator_params":
                                    {"n_particles": 100, "resampler": "residual"}}),
    ("cart_spring", "6s", 2.0, "pid", {"gains": "paper", "derivative": "rate",
                                       "integral": "forward"}),
    ("cstr", "6.5min", 1.0, "cacc", {"variant": "minimal"}),
    ("cstr", "15min", 6.0, "steady", {}),
    ("cstr", "6.5min", 1.0, "hold", {}),
    ("cart_spring", "6s", 2.0, "lqr", {}),
    ("cstr", "6.5min", 1.0, "lqr", {"estimator": "ekf"}),
]
#: record entries that measure time, not results
TIMING = {"wall_time_s", "build_time_s", "reset_time_s", "loop_time_s", "step_time_ms"}


#: prediction models other than the plant's default, per cell: the do-mpc case predicts with
#: RK4 x 2 as studies/dompc_cstr.toml does (with the default Euler model its 16-scenario SQP
#: takes ~20 s per step, which the reuse check does not need)
MODELS = {("van_de_vusse", "dompc"): {"method": "rk4", "substeps": 2}}


def _spec(plant, case, duration, name, params, seed):
    return RunSpec(
        variant=f"{plant} {case}", controller=name, seed=seed, index=seed,
        plant=PlantSpec.of(plant, case, "gaussian", {"duration": duration}),
        controller_name=name, params=FrozenMap(params), band=None, tail=0.25,
        convention="sum", model=FrozenMap(MODELS.get((plant, case), {})))


def _results(record):
    """The record without what measures time (wall and step times)."""
    out = {k: v for k, v in record.items() if k not in TIMING}
    out["metrics"] = {k: v for k, v in record["metrics"].items() if not k.startswith("time_")}
    return out


def _assert_same(a, b):
    (rec_a, arr_a), (rec_b, arr_b) = a, b
    assert rec_a["status"] == rec_b["status"] != "error", rec_a.get("message")
    # as JSON: NaN (no estimate: the baselines' RMSE) equals NaN there
    assert json.dumps(_results(rec_a), sort_keys=True) == json.dumps(_results(rec_b),
                                                                      sort_keys=True)
    assert arr_a.keys() == arr_b.keys()
    for key in arr_a.keys() - {"step_time"}:
        np.testing.assert_array_equal(arr_a[key], arr_b[key], err_msg=key)


@pytest.mark.parametrize(("plant", "case", "duration", "name", "params"), CELLS,
                         ids=[f"{c[3]}-{c[0]}-{json.dumps(c[4])}" for c in CELLS])
def test_reused_loop_runs_like_a_fresh_one(plant, case, duration, name, params):
    clear_loop_cache()
    fresh = {}
    for seed in (3, 4):
        clear_loop_cache()
        fresh[seed] = execute(_spec(plant, case, duration, name, params, seed))
    clear_loop_cache()
    spec = _spec(plant, case, duration, name, params, 4)
    loop = closed_loop(spec)
    # another episode first (a different seed), then the one to compare, then again
    reused = [execute(_spec(plant, case, duration, name, params, s)) for s in (3, 4, 3)]
    assert closed_loop(spec) is loop and reused[1][0]["build_time_s"] == 0.0
    _assert_same(reused[0], fresh[3])
    _assert_same(reused[1], fresh[4])
    _assert_same(reused[2], fresh[3])
    clear_loop_cache()


def test_closed_loop_run_equals_simulate_and_repeats(cstr):
    loop = ClosedLoop(cstr, create_controller("mppi", {"samples": 40}), duration=1.0)
    a, b = loop.run(5), loop.run(5)
    c = simulate(cstr, create_controller("mppi", {"samples": 40}), 5, duration=1.0)
    for other in (b, c):
        for key in ("x", "x_hat", "y", "u", "r", "t"):
            np.testing.assert_array_equal(getattr(a, key), getattr(other, key))
        assert a.info == other.info and a.meta == other.meta


def test_the_cache_is_per_thread():
    spec = _spec("cstr", "6.5min", 0.5, "pid", {}, 0)
    clear_loop_cache()
    mine = closed_loop(spec)
    theirs = []
    thread = threading.Thread(target=lambda: theirs.append(closed_loop(spec)))
    thread.start()
    thread.join()
    assert closed_loop(spec) is mine and theirs[0] is not mine
    clear_loop_cache()


class _FailingBuild:
    """A controller whose construction fails (a solver that cannot be set up, say)."""

    summary = "test: build raises"
    needs_true_state = False
    builds = 0

    @dataclass(frozen=True)
    class Config:
        pass

    def __init__(self, config=None):
        self.config = config

    def build(self, problem):
        type(self).builds += 1
        raise RuntimeError("cannot build (test)")

    def reset(self, rng):
        pass

    def step(self, k, y):
        raise AssertionError("never reached")


def test_a_failed_build_is_an_error_record_and_not_cached():
    register_controller("failing_build", _FailingBuild)
    try:
        spec = _spec("cstr", "6.5min", 0.5, "failing_build", {}, 0)
        clear_loop_cache()
        for expected_builds in (1, 2):  # built (and failed) again: nothing was cached
            rec, arrays = execute(spec)
            assert rec["status"] == "error" and arrays is None
            assert "cannot build" in rec["message"] and rec["build_time_s"] > 0
            assert _FailingBuild.builds == expected_builds
    finally:
        registry._extra["controller"].pop("failing_build", None)
        clear_loop_cache()


def test_rebuilding_for_another_plant_resolves_auto_again(cstr, quad1):
    ctrl = create_controller("pid")
    simulate(cstr, ctrl, 0, duration=0.2)
    assert not ctrl.needs_true_state and ctrl.describe()["estimator_used"] == "ekf"
    simulate(quad1, ctrl, 0, duration=0.1)
    assert ctrl.needs_true_state and ctrl.describe()["estimator_used"] == "true"
    plant = create_plant("cstr", "6.5min")
    run = simulate(plant, ctrl, 0, duration=0.2)
    assert run.status == "ok" and not ctrl.needs_true_state


THREADED_STUDY = """
[study]
runs = 3
seed = 11

[[variant]]
label = "CSTR"
plant = "cstr"
duration = 1.0

[[controller]]
label = "PID+PF"
name = "pid"
estimator = "pf"
params = { estimator_params = { n_particles = 100 } }

[[controller]]
label = "MPPI"
name = "mppi"
params = { samples = 40 }

[[controller]]
label = "CACC"
name = "cacc"
params = { variant = "robust" }
"""


def test_threaded_dask_workers_give_the_serial_numbers(tmp_path):
    """Two threads in one worker process share nothing mutable: the resamplers draw from the
    run's Generator (not numpy's global state), code generation never changes the working
    directory, and each thread keeps its own built loops."""
    import textwrap

    from nmpcbench.study.load import load_study
    from nmpcbench.study.runner import load_records, run_study

    distributed = pytest.importorskip("distributed")
    path = tmp_path / "study.toml"
    path.write_text(textwrap.dedent(THREADED_STUDY))
    study = load_study(path)
    run_study(study, tmp_path / "serial", workers=1, progress=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        run_study(study, tmp_path / "dask", scheduler=cluster.scheduler_address,
                  progress=False)
    out = {}
    for name in ("serial", "dask"):
        recs = sorted(load_records(tmp_path / name, study), key=lambda r: r["key"])
        out[name] = [(r["key"], r["status"], _results(r)["metrics"]) for r in recs]
    assert len(out["serial"]) == 9 and out["serial"] == out["dask"]
