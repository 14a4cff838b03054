"""The architecture as a test: the package layout, the import direction between the layers,
and that the framework names no plant or controller module."""

import ast
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "nmpcbench"
#: layer -> the framework layers it may import (itself included)
ALLOWED = {
    "core": {"core"},
    "compute": {"core", "compute"},
    "plugins": {"core", "plugins"},
    "study": {"core", "compute", "plugins", "study"},
    "report": {"core", "compute", "plugins", "study", "report"},
}
PLUGIN_PACKAGES = ("nmpcbench.plants", "nmpcbench.controllers")


def _imports(path: Path) -> list[str]:
    """Absolute module names imported by ``path`` (relative imports resolved)."""
    tree = ast.parse(path.read_text())
    rel = path.relative_to(ROOT).with_suffix("")
    package = ".".join(rel.parts[:-1])
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            out.append(mod)
            out += [f"{mod}.{a.name}" for a in node.names]
    return out


def _framework_modules():
    return sorted(p for p in PKG.rglob("*.py"))


@pytest.mark.parametrize("path", _framework_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_one_way(path):
    rel = path.relative_to(PKG).parts
    layer = rel[0] if len(rel) > 1 else None
    for mod in _imports(path):
        assert not mod.startswith(PLUGIN_PACKAGES), (
            f"{path.relative_to(ROOT)} imports {mod}: the framework must not name a plant or "
            "controller (they plug in through entry points)")
        if layer is None or not mod.startswith("nmpcbench."):
            continue
        target = mod.split(".")[1]
        if target in ALLOWED:
            assert target in ALLOWED[layer], (
                f"{path.relative_to(ROOT)} ({layer} layer) imports {mod} ({target} layer)")
        else:  # the application modules on top (cli, tune) and the package itself
            assert mod.split(".")[1] not in ("cli", "tune", "pipeline"), (
                f"{path.relative_to(ROOT)} imports the application module {mod}")


def test_every_package_is_listed_for_installation():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = cfg["package-dir"]
    listed = set(cfg["packages"])
    found = set()
    for name, folder in dirs.items():
        base = ROOT / folder
        for init in base.rglob("__init__.py"):
            rel = init.parent.relative_to(base)
            found.add(".".join((name, *rel.parts)))
    assert found == listed, f"pyproject lists {sorted(listed)}, the folders hold {sorted(found)}"
    assert {n.split(".")[0] for n in listed} == {"nmpcbench"}, "install exactly one import name"
