"""Shipped studies by name: ``nmpcbench run quick`` works from any folder after any install.

The study files live in the package ``nmpcbench.studies`` (the repository's ``studies/``
folder, installed as package data with the paper's values and the baselines), so a name
resolves to a real file whose relative paths (``paper_values``) resolve beside it.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from nmpcbench.core.errors import ConfigError


def shipped_studies() -> dict[str, Path]:
    """Name -> path of every study file that ships with the package."""
    try:
        root = Path(str(resources.files("nmpcbench.studies")))
    except ModuleNotFoundError:  # a source tree without the data package
        return {}
    return {p.stem: p for p in sorted(root.glob("*.toml"))}


def resolve_study(study: str | Path) -> Path:
    """``study`` as a path when it names a file; else the shipped study of that name.

    A name is what ``nmpcbench list`` and the README call a study: ``quick``,
    ``paper_table5``, ... (the file name without ``.toml``; ``quick.toml`` works too).
    """
    path = Path(study)
    if path.is_file():
        return path
    name = path.name.removesuffix(".toml")
    shipped = shipped_studies()
    if path.parent == Path(".") and name in shipped:
        return shipped[name]
    if path.exists():
        raise ConfigError(f"study {str(study)!r} is a folder, not a study file, nor a shipped "
                          "study's name; give the path of a .toml file")
    names = ", ".join(shipped) or "none found"
    raise ConfigError(f"study {str(study)!r}: no such file, nor a shipped study of that name; "
                      f"give a study file's path or one of: {names}")
