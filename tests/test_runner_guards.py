"""Runner guards: what would hang, mix or destroy results is refused before anything runs, with
one line naming the input and the fix (exit 2). Tiny studies: a PID on the CSTR for 0.5 min."""

import errno
import json
import os
import subprocess
import sys
import textwrap
import time
import tracemalloc
from itertools import count, islice

import numpy as np
import pytest
import study_helpers

import nmpcbench as nb
from nmpcbench.cli import main
from nmpcbench.study import folder
from nmpcbench.study import provenance as prov
from nmpcbench.study.config import MAX_FILE_BYTES, MAX_RUNS, MAX_SWEEP_VALUES
from nmpcbench.study.folder import LOCK_NAME
from nmpcbench.study.load import load_study
from nmpcbench.study.records import record_paths
from nmpcbench.study.runner import count_runs, expand, iter_runs, load_records, run_study
from nmpcbench.study.workers import WorkerPool

STUDY = """
[study]
name = "{name}"
runs = {runs}
{study}
[[variant]]
label = "CSTR"
plant = "cstr"
duration = 0.5
[[controller]]
label = "PID"
name = "pid"
{controller}
"""


def _file(tmp_path, name="guards", runs="2", study="", controller="", file="s.toml"):
    path = tmp_path / file
    path.write_text(textwrap.dedent(STUDY.format(name=name, runs=runs, study=study,
                                                 controller=controller)))
    return path


def _run(path, out, *extra):
    return main(["run", str(path), "--out", str(out), "--workers", "1", "--quiet",
                 "--no-plots", *extra])


def _one_line(capsys, *must):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert "Traceback" not in err[0] and "unexpected" not in err[0], err
    for text in must:
        assert text in err[0], err
    return err[0]


# ----------------------------------------------------------------------------- lazy runs
def test_runs_are_made_lazily_and_a_billion_runs_start_at_once(tmp_path):
    path = _file(tmp_path, runs="1000000000")
    study = load_study(path, force=True)
    assert count_runs(study) == 10**9
    tracemalloc.start()
    first = list(islice(iter_runs(study), 1000))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert [s.seed for s in first[:3]] == [0, 1, 2] and peak < 5e6
    assert first == expand(load_study(_file(tmp_path, runs="1000", file="t.toml")))
    # the runner starts the first runs at once (no list of 10**9 specs is built): a Ctrl-C
    # (the dither controller's interrupt) at its 3rd run ends it with their records kept
    text = STUDY.format(name="big", runs="1000000000", study='imports = ["study_helpers"]',
                        controller="") + ('[[controller]]\nname = "dither"\n'
                                          "params = { interruptible = true }\n")
    big = load_study(_write(tmp_path / "big.toml", text), force=True)
    study_helpers.INTERRUPT["countdown"] = 3
    t0 = time.perf_counter()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_study(big, tmp_path / "big", workers=1, progress=False)
    finally:
        study_helpers.INTERRUPT["countdown"] = None
    assert time.perf_counter() - t0 < 60
    # seed-major: PID 0, dither 0, PID 1, dither 1, PID 2, then dither 2 is interrupted
    assert len(list((tmp_path / "big" / "runs").rglob("*.json"))) == 5


def _write(path, text):
    path.write_text(text)
    return path


def test_worker_pool_reads_its_tasks_lazily():
    with WorkerPool(2, abs) as pool:  # an endless iterator of tasks
        got = dict(islice(pool.imap_unordered(-i for i in count()), 6))
    assert len(got) == 6 and all(v == i for i, v in got.items())


# ----------------------------------------------------------------------------- caps, counts
def test_runs_above_the_cap_need_force(tmp_path, capsys):
    path = _file(tmp_path, runs=str(MAX_RUNS + 1))
    out = tmp_path / "out"
    assert _run(path, out) == 2
    _one_line(capsys, str(path), "study.runs", f"cap of {MAX_RUNS}", "--force")
    assert not out.exists()
    assert load_study(path, force=True).runs == MAX_RUNS + 1


def test_sweep_above_the_cap_needs_force(tmp_path, capsys):
    values = ", ".join(str(1.0 + i / 1e4) for i in range(MAX_SWEEP_VALUES + 1))
    path = _file(tmp_path, controller=f"sweep = {{ kp = [{values}] }}")
    assert _run(path, tmp_path / "out") == 2
    _one_line(capsys, "controller[0].sweep.kp", f"{MAX_SWEEP_VALUES + 1} values", "--force")
    assert len(load_study(path, force=True, build=False).controllers) == MAX_SWEEP_VALUES + 1


def test_a_study_file_above_the_cap_is_refused_before_parsing(tmp_path, capsys):
    values = ", ".join(["1.0"] * (MAX_FILE_BYTES // 5 + 1))  # a million-value sweep, scaled
    path = _file(tmp_path, controller=f"sweep = {{ kp = [{values}] }}")
    t0 = time.perf_counter()
    assert _run(path, tmp_path / "out") == 2
    assert time.perf_counter() - t0 < 5  # not parsed (tomllib took 30 s for 10**6 values)
    _one_line(capsys, str(path), f"more than the cap of {MAX_FILE_BYTES}", "--force")


@pytest.mark.parametrize("line,key", [("runs = 1e9", "runs"), ("runs = 2.0", "runs"),
                                      ("seed = 3.0", "seed"), ("bootstrap = 2e3", "bootstrap")])
def test_counts_must_be_toml_integers(tmp_path, capsys, line, key):
    path = tmp_path / "s.toml"
    path.write_text(_file(tmp_path).read_text().replace("runs = 2", line))
    out = tmp_path / "out"
    assert _run(path, out) == 2
    _one_line(capsys, f"study.{key}", "is not an integer")
    assert not out.exists()


# ----------------------------------------------------------------------------- the file
@pytest.mark.parametrize("data,problem", [
    (b"\xef\xbb\xbf", "starts with a UTF-8 byte-order mark (BOM)"),
    (b"\xff\xfe", "UTF-16 byte-order mark"),
    (b"# caf\xe9\n", "not UTF-8 text (byte 0xe9 at offset 5, line 1)"),
])
def test_encoding_problems_are_named(tmp_path, capsys, data, problem):
    path = tmp_path / "s.toml"
    path.write_bytes(data + _file(tmp_path, file="ok.toml").read_bytes())
    assert _run(path, tmp_path / "out") == 2
    _one_line(capsys, str(path), problem)


def test_a_missing_paper_values_file_is_refused_even_unused(tmp_path, capsys):
    path = _file(tmp_path, study='paper_values = "paper/none.csv"')
    assert _run(path, tmp_path / "out") == 2
    _one_line(capsys, str(path), "study.paper_values", "cannot read",
              "none.csv (it does not exist)")


@pytest.mark.parametrize("study,controller,what", [
    ('description = "{long}"', "", "study.description"),
    ("", 'label = "{label}"', "label"),
])
def test_text_fields_over_the_limit_are_refused(tmp_path, capsys, study, controller, what):
    path = tmp_path / "s.toml"
    text = _file(tmp_path, study=study).read_text().replace("{long}", "x" * 20_000)
    if controller:
        text = text.replace('label = "PID"', controller.replace("{label}", "P" * 300))
    path.write_text(text)
    assert _run(path, tmp_path / "out") == 2
    line = _one_line(capsys, str(path), what, "more than the limit")
    assert len(line) < 500


# ----------------------------------------------------------------------------- the folder
def test_second_run_into_a_locked_folder_is_refused_naming_the_pid(tmp_path, capsys):
    path = _file(tmp_path)
    out = tmp_path / "out"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom nmpcbench.study.folder import locked\n"
         f"with locked({str(out)!r}):\n    print('held', flush=True)\n    time.sleep(60)"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert _run(path, out) == 2
        _one_line(capsys, str(out), f"PID {holder.pid}", "another --out")
        assert not (out / "runs").exists()
    finally:
        holder.kill()
        holder.wait()
    assert _run(path, out) == 0  # the holder died: its lock is taken over


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "out"
    out.mkdir()
    (out / LOCK_NAME).write_text(f"{dead.pid}\n")
    study = load_study(_file(tmp_path))
    assert run_study(study, out, workers=1, progress=False).executed == 2


def test_a_folder_of_another_study_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "out"
    first, other = _file(tmp_path), _file(tmp_path, name="other", file="o.toml")
    assert _run(first, out) == 0
    capsys.readouterr()
    before = (out / "table.md").read_text()
    assert _run(other, out) == 2
    _one_line(capsys, str(out), "study 'guards', not 'other'", "--overwrite")
    assert (out / "table.md").read_text() == before
    assert json.loads((out / "study.json").read_text())["name"] == "guards"
    assert _run(first, out) == 0  # the same study resumes
    assert _run(other, out, "--overwrite") == 0
    assert json.loads((out / "study.json").read_text())["name"] == "other"
    res = run_study(load_study(other), out, workers=1, progress=False)
    assert res.executed == 0 and res.resumed == 2


@pytest.mark.parametrize("setup,match", [
    (lambda out: out.write_text("x"), "is a file, not a folder"),
    (lambda out: None, "cannot create the results folder (Not a directory)"),
])
def test_out_that_cannot_be_a_folder_exits_2_with_one_line(tmp_path, capsys, setup, match):
    target = tmp_path / "out"
    setup(target)
    if not target.exists():  # below a file
        (tmp_path / "file").write_text("x")
        target = tmp_path / "file" / "out"
    assert _run(_file(tmp_path), target) == 2
    _one_line(capsys, str(target), match)


class _ReadOnly:
    """``os`` as the folder module sees it in a read-only folder (for a root user, whom
    permissions do not stop): opening a file for writing is refused."""

    def __getattr__(self, name):
        return getattr(os, name)

    @staticmethod
    def open(path, flags, *args):
        raise PermissionError(errno.EACCES, "Permission denied", str(path))


def test_a_read_only_out_exits_2_with_one_line(tmp_path, capsys, monkeypatch):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        if os.access(out, os.W_OK):  # root: the refusal the kernel would give
            monkeypatch.setattr(folder, "os", _ReadOnly())
        assert _run(_file(tmp_path), out) == 2
        _one_line(capsys, str(out), "cannot write the lock file", "Permission denied",
                  "--out")
        assert not (out / "runs").exists()
    finally:
        out.chmod(0o755)


def test_an_os_error_of_another_command_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "no" / "such" / "m.json"
    assert main(["simulate", "--plant", "cstr", "--controller", "pid", "--duration", "0.2",
                 "--json", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "unexpected" not in err[0], err


def test_resume_on_another_evaluation_path_is_refused_naming_what_differs(tmp_path, capsys,
                                                                         monkeypatch):
    path = _file(tmp_path)
    out = tmp_path / "out"
    monkeypatch.setenv("NMPCBENCH_CFLAGS", "-O1")
    assert _run(path, out) == 0
    monkeypatch.delenv("NMPCBENCH_CFLAGS")
    capsys.readouterr()
    assert _run(path, out) == 2
    _one_line(capsys, str(out), "2 of 2 records", "cflags '-O1' -> ''", "--overwrite",
              "new --out")
    assert _run(path, out, "--other-code", "rerun") == 0
    assert _run(path, out) == 0  # now all on this path: resumes


def test_path_differences_cover_the_whole_evaluation_path():
    here = prov.provenance()
    assert {"compiler", "compiler_version", "cflags", "eval_path", "casadi", "numpy",
            "cpu_flags", "source_hash"} <= set(here)
    assert prov.path_differences(here, here) == []
    for key in prov.EVALUATION_PATH:
        old = {**here, key: "other"}
        assert prov.path_differences(old, here) == [f"{key} 'other' -> {here[key]!r}"]
    old = {k: v for k, v in here.items() if k != "cpu_flags"}  # a record made before the key
    assert prov.path_differences(old, here) == []


# ----------------------------------------------------------------------------- records
DAMAGE = {
    "truncated JSON": (lambda js, npz: js.write_text(js.read_text()[:40]), "not valid JSON"),
    "emptied JSON": (lambda js, npz: js.write_text(""), "not valid JSON"),
    "missing key": (lambda js, npz: js.write_text(json.dumps(
        {k: v for k, v in json.loads(js.read_text()).items() if k != "metrics"})),
        "missing keys ['metrics']"),
    "wrong key": (lambda js, npz: js.write_text(json.dumps(
        {**json.loads(js.read_text()), "key": "cstr/pid/seed_000002"})), "is not its place"),
    "deleted NPZ": (lambda js, npz: npz.unlink(), "trajectories seed_000001.npz are missing"),
    "damaged NPZ": (lambda js, npz: npz.write_bytes(b"junk"), "not an NPZ archive"),
}


@pytest.mark.parametrize("kind", list(DAMAGE))
def test_a_damaged_record_is_named_and_repair_reruns_exactly_it(tmp_path, capsys, kind):
    path = _file(tmp_path, runs="3")
    out = tmp_path / "out"
    study = load_study(path)
    run_study(study, out, workers=1, progress=False)
    spec = next(s for s in iter_runs(study) if s.seed == 1)
    js, npz = record_paths(out, spec.key)
    good = json.loads(js.read_text())["metrics"]
    damage, problem = DAMAGE[kind]
    damage(js, npz)
    assert _run(path, out) == 2
    _one_line(capsys, str(js), problem, "--repair")
    with pytest.raises(nb.ConfigError, match=r"seed_000001.json: damaged run record.*--repair"):
        load_records(out, study)
    res = run_study(study, out, workers=1, progress=False, repair=True)
    assert res.executed == 1 and res.resumed == 2
    repaired = {r["seed"]: r for r in load_records(out, study)}
    assert sorted(repaired) == [0, 1, 2] and npz.is_file()
    assert np.array_equal(repaired[1]["metrics"]["ISE"], good["ISE"])


# ----------------------------------------------------------------------------- workers
FAKE = "raise ImportError('the fake nmpcbench of the working directory was imported')\n"


def test_a_fake_package_in_the_working_directory_cannot_shadow_the_workers(tmp_path,
                                                                          monkeypatch):
    study = load_study(_file(tmp_path))
    cwd = tmp_path / "elsewhere"
    (cwd / "nmpcbench").mkdir(parents=True)
    (cwd / "nmpcbench" / "__init__.py").write_text(FAKE)
    monkeypatch.chdir(cwd)
    res = run_study(study, tmp_path / "out", workers=2, progress=False)
    assert res.executor == "2 processes" and res.outcomes == {"success": 2}
