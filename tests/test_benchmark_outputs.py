"""Benchmark scripts write the committed ``benchmarks/results/`` only with ``--record``, and
atomically (no benchmark is run here: the parsers are asked for ``--help``)."""

import argparse
import ast
import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p for p in BENCH.glob("*.py") if not p.name.startswith("_"))


@pytest.fixture(scope="module")
def results_mod():
    sys.path.insert(0, str(BENCH))
    try:
        import _results

        yield _results
    finally:
        sys.path.remove(str(BENCH))


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"_bench_{path.stem}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # a script's dataclasses look their module up there
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.modules.pop(spec.name, None)
    return mod


def test_there_are_scripts():
    assert len(SCRIPTS) >= 10


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.stem)
def test_every_script_exposes_record(path, results_mod, monkeypatch, capsys):
    """The script's own parser (built in ``main``) offers ``--record`` and ``--out``."""
    source = path.read_text()
    assert "ArgumentParser" in source, f"{path.name} has no command-line parser"
    assert "add_output_args(" in source, f"{path.name} does not use _results.add_output_args"
    monkeypatch.syspath_prepend(str(BENCH))
    monkeypatch.setattr(sys, "argv", [str(path), "--help"])
    mod = _load(path)
    with pytest.raises(SystemExit) as exc:
        mod.main()
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--record" in out and "--out" in out


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.stem)
def test_no_script_names_the_committed_folder_itself(path):
    """Paths into benchmarks/results are made only by _results (no ``/ "results"`` and no
    ``"benchmarks/results..."`` literal in code; docstrings may mention it)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
            for side in (node.left, node.right):
                assert not (isinstance(side, ast.Constant) and side.value == "results"), \
                    f"{path.name}:{node.lineno} builds a results path itself"
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("Path", "open")):
            for arg in node.args:
                assert not (isinstance(arg, ast.Constant) and isinstance(arg.value, str)
                            and "benchmarks/results" in arg.value), \
                    f"{path.name}:{node.lineno} names benchmarks/results"


def _parse(results_mod, *argv):
    ap = argparse.ArgumentParser()
    results_mod.add_output_args(ap, "x.json")
    return ap.parse_args(list(argv))


def test_default_is_not_the_committed_folder(results_mod):
    default = results_mod.output_path(_parse(results_mod)).resolve()
    assert not default.is_relative_to(BENCH / "results")
    assert default == (BENCH.parent / "results" / "benchmarks" / "x.json").resolve()
    assert results_mod.output_path(_parse(results_mod), "x.png").parent == default.parent


def test_record_and_out(results_mod, tmp_path):
    assert results_mod.output_path(_parse(results_mod, "--record")) == BENCH / "results" / "x.json"
    out = tmp_path / "y.json"
    assert results_mod.output_path(_parse(results_mod, "--out", str(out))) == out
    assert results_mod.output_path(_parse(results_mod, "--out", str(out)), "f.png") == \
        tmp_path / "f.png"


def test_record_with_out_is_refused(results_mod, capsys):
    with pytest.raises(SystemExit) as exc:
        _parse(results_mod, "--record", "--out", "a.json")
    assert exc.value.code == 2
    assert "not allowed with" in capsys.readouterr().err


def test_writes_are_atomic(results_mod, tmp_path):
    path = tmp_path / "sub" / "r.json"
    results_mod.write_results(path, {"a": 1})
    assert json.loads(path.read_text()) == {"a": 1}
    with pytest.raises(RuntimeError), results_mod.atomic_path(path) as tmp:
        assert tmp.suffix == ".json" and tmp.parent == path.parent
        tmp.write_text('{"a": ')  # interrupted half-way
        raise RuntimeError("interrupted")
    assert json.loads(path.read_text()) == {"a": 1}
    assert sorted(p.name for p in path.parent.iterdir()) == ["r.json"]
