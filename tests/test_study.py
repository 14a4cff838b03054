"""The study runner: same numbers on every executor, resume after an interruption, failed runs
kept and counted, config errors stop the study."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import study_helpers

from nmpcbench.core.errors import ConfigError
from nmpcbench.study.load import load_study
from nmpcbench.study.records import record_paths
from nmpcbench.study.runner import expand, load_records, run_study
from nmpcbench.study.summary import summarize

STUDY = """
[study]
runs = 3
seed = 5
reference = "PID"
imports = ["study_helpers"]

[[variant]]
label = "CSTR"
plant = "cstr"
duration = 1.5

[[variant]]
label = "cart"
plant = "cart_spring"

[[controller]]
label = "PID"
name = "pid"

[[controller]]
label = "dither"
name = "dither"
params = { amplitude = 0.5, kp = 20.0 }
"""


def study_file(tmp_path, text=STUDY):
    path = tmp_path / "study.toml"
    path.write_text(textwrap.dedent(text))
    return path


def numbers(out, study):
    """Every number of every record (trajectories without the wall-clock step times)."""
    recs = sorted(load_records(out, study), key=lambda r: r["key"])
    res = []
    for r in recs:
        m = {k: v for k, v in r["metrics"].items() if not k.startswith("time_")}
        with np.load(record_paths(out, r["key"])[1]) as z:
            arrays = {k: z[k] for k in ("x", "x_hat", "y", "u", "r")}
        res.append((r["key"], r["outcome"], json.dumps(m, sort_keys=True), arrays))
    return res


def assert_same(a, b):
    assert len(a) == len(b) > 0
    for (ka, oa, ma, xa), (kb, ob, mb, xb) in zip(a, b, strict=True):
        assert (ka, oa, ma) == (kb, ob, mb)
        for k in xa:
            np.testing.assert_array_equal(xa[k], xb[k], err_msg=f"{ka} {k}")


def test_serial_processes_and_dask_give_the_same_numbers(tmp_path):
    study = load_study(study_file(tmp_path))
    run_study(study, tmp_path / "serial", workers=1, progress=False)
    run_study(study, tmp_path / "procs", workers=2, progress=False)
    serial = numbers(tmp_path / "serial", study)
    assert_same(serial, numbers(tmp_path / "procs", study))
    # the dither controller really draws from its rng: its runs differ across seeds
    dith = [x for k, _, _, x in serial if "/dither/" in k and k.startswith("cstr")]
    assert not np.array_equal(dith[0]["u"], dith[1]["u"])
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        run_study(study, tmp_path / "dask", scheduler=cluster.scheduler_address,
                  progress=False)
    assert_same(serial, numbers(tmp_path / "dask", study))


def test_interrupted_study_resumes_and_loses_nothing(tmp_path):
    text = STUDY.replace("kp = 20.0 }", "kp = 20.0, interruptible = true }")
    study = load_study(study_file(tmp_path, text))
    n = len(expand(study))
    study_helpers.INTERRUPT["countdown"] = 4  # Ctrl-C at the 4th dither run
    try:
        with pytest.raises(KeyboardInterrupt):
            run_study(study, tmp_path / "out", workers=1, progress=False)
    finally:
        study_helpers.INTERRUPT["countdown"] = None
    done = load_records(tmp_path / "out", study)
    assert 0 < len(done) < n
    assert not list((tmp_path / "out").rglob("*.tmp"))  # no half-written record left
    first = {r["key"]: r["metrics"]["ISE"] for r in done}
    res = run_study(study, tmp_path / "out", workers=1, progress=False)
    assert res.resumed == len(done) and res.executed == n - len(done)
    again = {r["key"]: r["metrics"]["ISE"] for r in load_records(tmp_path / "out", study)}
    assert len(again) == n
    assert all(np.array_equal(again[k], v, equal_nan=True) for k, v in first.items())
    run_study(study, tmp_path / "fresh", workers=1, progress=False)
    assert_same(numbers(tmp_path / "out", study), numbers(tmp_path / "fresh", study))


def test_changed_study_reruns_only_the_changed_cells(tmp_path):
    study = load_study(study_file(tmp_path))
    run_study(study, tmp_path / "out", workers=1, progress=False)
    changed = load_study(study_file(tmp_path, STUDY.replace("amplitude = 0.5", "amplitude = 0.6")))
    res = run_study(changed, tmp_path / "out", workers=1, progress=False)
    n_dither = sum(1 for s in expand(changed) if s.controller == "dither")
    assert res.executed == res.stale == n_dither
    assert res.resumed == len(expand(changed)) - n_dither


def test_diverged_and_crashed_runs_are_kept_and_counted(tmp_path):
    text = """
    [study]
    runs = 4
    imports = ["study_helpers"]
    reference = "PID"
    [[variant]]
    label = "cart 40 s"
    plant = "cart_spring"
    duration = 40.0
    [[controller]]
    label = "PID"
    name = "pid"
    [[controller]]
    label = "push"
    name = "dither"
    params = { amplitude = 0.0, kp = -3.0 }
    [[controller]]
    label = "crash"
    name = "dither"
    params = { amplitude = 0.1, crash_on_odd_seeds = true }
    """
    study = load_study(study_file(tmp_path, text))
    res = run_study(study, tmp_path / "out", workers=2, progress=False)
    recs = load_records(tmp_path / "out", study)
    assert len(recs) == 12 and res.executed == 12
    push = [r for r in recs if r["controller"] == "push"]
    assert all(r["status"] == "diverged" and r["outcome"] == "diverged" for r in push)
    crash = [r for r in recs if r["controller"] == "crash"]
    errors = [r for r in crash if r["status"] == "error"]
    assert errors and len(errors) < len(crash)
    assert all("solver exploded" in r["message"] and "Traceback" in r["traceback"]
               for r in errors)
    summary = summarize(study, recs)
    comp = summary.comparisons[0]
    push, crash = comp.cell("push"), comp.cell("crash")
    assert push.outcomes == {"diverged": 4} and push.finite == 0 and push.success_rate == 0
    assert crash.outcomes.get("error") == len(errors)
    assert crash.finite == 4 - len(errors) and crash.recorded == 4 and crash.expected == 4
    diffs = {r.controller: r.differences for r in comp.paired[0].rows}
    assert diffs["crash"]["ISE"].n == 4 - len(errors)  # pairs of finite runs only


def test_config_error_inside_a_run_stops_the_study(tmp_path):
    text = STUDY.replace('label = "PID"\nname = "pid"', 'label = "PID"\nname = "pid"\n'
                         'params = { kp = [1.0, 2.0] }')
    with pytest.raises(ConfigError, match=r"study.toml: variant 'CSTR', controller 'PID': "
                       r"pid: kp needs"):
        load_study(study_file(tmp_path, text))  # building every cell at load sees it
    study = load_study(study_file(tmp_path, text), build=False)
    with pytest.raises(ConfigError, match=r"study.toml: a run stopped the study: variant "
                       r".CSTR., controller .PID., seed 5: pid: kp needs"):
        run_study(study, tmp_path / "out", workers=1, progress=False)


def test_records_carry_what_the_tables_need(tmp_path):
    study = load_study(study_file(tmp_path))
    run_study(study, tmp_path / "out", workers=1, progress=False)
    rec = next(r for r in load_records(tmp_path / "out", study) if r["controller"] == "dither")
    assert rec["info_counts"]["status"]["ok"] > 0 and rec["info_counts"]["status"]["slow"] > 0
    assert rec["plant"]["unmeasured"] in ([0], [])
    assert len(rec["step_time_ms"]) > 0 and rec["meta"]["seed"] == rec["seed"]


BLAS_STUDY = """
[study]
runs = 2
seed = 5

[[variant]]
label = "CSTR"
plant = "cstr"
duration = 1.0

[[controller]]
label = "NMPC+UKF"
name = "nmpc"
params = { estimator = "ukf" }

[[controller]]
label = "NMPC+PF"
name = "nmpc"
params = { estimator = "pf" }

[[controller]]
label = "MPPI"
name = "mppi"
"""


def test_a_serial_run_on_the_default_blas_pool_gives_the_workers_numbers(tmp_path):
    """The workers (and this test process) run BLAS on one thread; a serial run in a user's
    process runs it on the default pool. The UKF's and the particle filter's linear algebra
    and MPPI's weights then give the same bits either way."""
    path = study_file(tmp_path, BLAS_STUDY)
    study = load_study(path)
    run_study(study, tmp_path / "procs", workers=2, progress=False)
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    code = ("import sys; from nmpcbench.study.load import load_study; "
            "from nmpcbench.study.runner import run_study; "
            "run_study(load_study(sys.argv[1]), sys.argv[2], workers=1, progress=False)")
    subprocess.run([sys.executable, "-c", code, str(path), str(tmp_path / "serial")],
                   env=env, check=True, cwd=tmp_path, timeout=600)
    assert_same(numbers(tmp_path / "procs", study), numbers(tmp_path / "serial", study))
