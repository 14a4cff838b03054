"""The test session's evaluation path (tests/conftest.py): tests interpret what they ask to have
compiled "where possible", unless marked ``compiled`` (or ``slow``); explicit paths are kept."""

import os

import casadi as ca
import pytest
from conftest import SESSION_EVAL_PATH

from nmpcbench.compute import codegen
from nmpcbench.core.simulate import controller_rng, make_problem

pytestmark = pytest.mark.skipif(SESSION_EVAL_PATH is not None,
                                reason="NMPCBENCH_EVAL_PATH set for the whole session")


def _fn():
    x = ca.SX.sym("x", 2)
    return ca.Function("eval_path_probe", [x], [ca.sin(x) * 2.0])


def test_unmarked_tests_interpret(cstr):
    assert os.environ["NMPCBENCH_EVAL_PATH"] == "interpreted"
    assert codegen.compile_function(_fn()).path == "interpreted"
    from nmpcbench.plugins.registry import create_controller

    ctrl = create_controller("cacc", {})  # the fused loop, "auto" by default
    ctrl.build(make_problem(cstr, duration=cstr.dt))
    ctrl.reset(controller_rng(0))
    assert ctrl.eval_path == "interpreted"


@pytest.mark.compiled
def test_marked_tests_compile_where_a_compiler_works():
    assert os.environ["NMPCBENCH_EVAL_PATH"] == "auto"
    got = codegen.compile_function(_fn())
    assert got.path == ("compiled" if codegen.find_compiler() else "interpreted")


def test_an_explicit_path_is_kept():
    if codegen.find_compiler() is None:
        pytest.skip("no C compiler")
    assert codegen.compile_function(_fn(), "compiled").path == "compiled"
