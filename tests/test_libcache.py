"""The compiled-library cache: one build per key across processes, the quick first build and
the optimized one later, with the same numbers (nmpcbench.compute.libcache)."""

import os
import subprocess
import sys
import textwrap
import time

import casadi as ca
import numpy as np
import pytest

from nmpcbench.compute import codegen, libcache
from nmpcbench.core.errors import ConfigError

pytestmark = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


def _function(name: str = "lc_f") -> ca.Function:
    """A Function with the operations whose rounding an optimizer could change if it were
    allowed to: transcendental calls, divisions, powers, sums of products (FMA candidates)."""
    x, y = ca.SX.sym("x", 6), ca.SX.sym("y", 6)
    e = ca.sin(x) * ca.cos(y) + ca.exp(-x * x) / (1 + y * y) + x**3 - ca.sqrt(1 + x * x) * y
    e = e + ca.log1p(ca.fabs(x)) * ca.tanh(y) + ca.atan2(x, y) + x * y + y * x * x
    return ca.Function(name, [x, y], [ca.cumsum(e), ca.dot(x, e) * y])


def _logging_cc(tmp_path, delay_s: float = 0.0):
    """A compiler wrapper that appends its -O flag to a log (and waits ``delay_s`` first, so
    that concurrent builders overlap)."""
    log = tmp_path / "cc.log"
    cc = tmp_path / "cc"
    cc.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        case "$*" in *--version*) exec {codegen.find_compiler()} "$@";; esac
        sleep {delay_s}
        for a in "$@"; do case "$a" in -O*) echo "$a" >> {log};; esac; done
        exec {codegen.find_compiler()} "$@"
        """))
    cc.chmod(0o755)
    return cc, log


def _builds(log):
    return log.read_text().split() if log.exists() else []


def _evaluate(fn: ca.Function) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    args = [rng.normal(size=6) * 3 for _ in range(2)]
    return [np.asarray(o) for o in fn(*args)]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("NMPCBENCH_CACHE_DIR", str(folder))
    monkeypatch.delenv("NMPCBENCH_CFLAGS", raising=False)
    return folder


def test_first_flags_lower_only_the_optimization_level():
    assert libcache.first_flags(("-O3", "-fno-semantic-interposition", "-ffp-contract=off",
                                 "-fPIC", "-shared")) == (
        "-Og", "-fno-semantic-interposition", "-ffp-contract=off", "-fPIC", "-shared")
    assert libcache.first_flags(("-O1", "-fPIC")) == ("-O1", "-fPIC")
    assert libcache.first_flags(("-O0", "-fPIC")) == ("-O0", "-fPIC")
    assert libcache.first_flags(("-Og", "-fPIC")) == ("-Og", "-fPIC")


def test_processes_building_one_library_compile_it_once(tmp_path, cache, monkeypatch):
    cc, log = _logging_cc(tmp_path, delay_s=1.5)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv("NMPCBENCH_FINAL_BUILD", "now")
    script = textwrap.dedent("""\
        import sys
        sys.path.insert(0, sys.argv[1])
        from test_libcache import _function
        from nmpcbench.compute import codegen
        print(codegen.compile_function(_function(), "compiled").library)
        """)
    procs = [subprocess.Popen([sys.executable, "-c", script, os.path.dirname(__file__)],
                              stdout=subprocess.PIPE, text=True) for _ in range(3)]
    libs = {p.communicate(timeout=300)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs)
    assert len(libs) == 1 and os.path.isfile(libs.pop())
    assert _builds(log) == ["-O2"]  # three processes, one gcc build


def test_quick_build_first_then_the_optimized_one_with_the_same_numbers(tmp_path, cache,
                                                                        monkeypatch):
    cc, log = _logging_cc(tmp_path)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv("NMPCBENCH_FINAL_BUILD", "background")
    fn = _function()
    first = codegen.compile_function(fn, "compiled")
    assert first.path == "compiled" and _builds(log)[0] == "-Og"
    deadline = time.monotonic() + 300
    while libcache.pending_builds(cache) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not libcache.pending_builds(cache)
    final = codegen.compile_function(fn, "compiled")
    assert final.library != first.library and sorted(_builds(log)) == ["-O2", "-Og"]
    again = codegen.compile_function(fn, "compiled")  # the optimized one, nothing scheduled
    assert again.library == final.library and len(_builds(log)) == 2
    for a, b, c in zip(_evaluate(first.fn), _evaluate(final.fn), _evaluate(fn), strict=True):
        assert np.array_equal(a, b)  # bit for bit: only the optimization level differs
        assert np.allclose(a, c, rtol=1e-12, atol=1e-12)


def test_modes_now_never_and_explicit_flags(tmp_path, cache, monkeypatch):
    cc, log = _logging_cc(tmp_path)
    monkeypatch.setenv("CC", str(cc))
    monkeypatch.setenv("NMPCBENCH_FINAL_BUILD", "never")
    codegen.compile_function(_function("lc_never"), "compiled")
    assert _builds(log) == ["-Og"] and not libcache.pending_builds(cache)
    monkeypatch.setenv("NMPCBENCH_FINAL_BUILD", "now")
    codegen.compile_function(_function("lc_now"), "compiled")
    assert _builds(log) == ["-Og", "-O2"]
    monkeypatch.setenv("NMPCBENCH_FINAL_BUILD", "background")
    monkeypatch.setenv("NMPCBENCH_CFLAGS", "-O3")  # built as given, at once
    codegen.compile_function(_function("lc_flags"), "compiled")
    assert _builds(log) == ["-Og", "-O2", "-O3"] and not libcache.pending_builds(cache)
    monkeypatch.setenv("NMPCBENCH_FINAL_BUILD", "later")
    with pytest.raises(ConfigError, match="NMPCBENCH_FINAL_BUILD"):
        codegen.compile_function(_function("lc_bad"), "compiled")


def test_a_lost_background_build_is_scheduled_again(tmp_path, cache):
    lib = cache / "lc_x_0123.so"
    cache.mkdir()
    pending = libcache.pending_path(lib)
    pending.parent.mkdir()
    pending.write_text("int x;")
    assert not libcache.schedule_final("/bin/false", ("-O2",), b"int x;", lib)  # under way
    old = time.time() - 2 * libcache.PENDING_STALE_S
    os.utime(pending, (old, old))
    assert libcache.schedule_final("/bin/false", ("-O2",), b"int x;", lib)  # taken as lost
    deadline = time.monotonic() + 60
    while pending.exists() and time.monotonic() < deadline:  # the failed build clears it
        time.sleep(0.1)
    assert not pending.exists() and not lib.exists()


@pytest.mark.slow
def test_a_closed_loop_on_the_quick_builds_equals_it_on_the_optimized_ones(cache, monkeypatch,
                                                                            cstr):
    """The first run on a new machine (quick -Og builds) and the next (the optimized builds
    of the background) give the same run bit for bit: CACC (the fused loop at -O3) fed by
    the EKF."""
    from nmpcbench.core.simulate import simulate
    from nmpcbench.plugins.registry import create_controller

    monkeypatch.setenv("NMPCBENCH_FINAL_BUILD", "background")
    monkeypatch.setenv("NMPCBENCH_EVAL_PATH", "compiled")
    params = {"variant": "robust"}
    cold = simulate(cstr, create_controller("cacc", params), 5, duration=2.0)
    quick = set(cache.glob("*.so"))
    deadline = time.monotonic() + 600
    while libcache.pending_builds(cache) and time.monotonic() < deadline:
        time.sleep(0.5)
    warm = simulate(cstr, create_controller("cacc", params), 5, duration=2.0)
    assert quick and len(set(cache.glob("*.so")) - quick) == len(quick)  # each in both builds
    for name in ("x", "u", "x_hat", "y"):
        assert np.array_equal(getattr(cold, name), getattr(warm, name), equal_nan=True), name
