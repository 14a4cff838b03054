"""The paper's tuning tables (Table 2: CACC, Table 4: PID), read from ``data/parameters.csv``
(a verbatim copy of ``shared/paper/parameters.csv``), keyed by ``Plant.problem_id``."""

from __future__ import annotations

import csv
from functools import cache
from importlib.resources import files

from nmpcbench.errors import ConfigError


@cache
def _rows() -> dict[str, dict[str, float]]:
    text = files("controllers").joinpath("data/parameters.csv").read_text()
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    return {
        row["problem"]: {k: float(v) for k, v in row.items() if k != "problem" and v != ""}
        for row in csv.DictReader(lines)
    }


def paper_parameters(problem_id: str) -> dict[str, float]:
    """Table 2 and Table 4 values for ``problem_id`` (e.g. ``"cstr"``, ``"quadrotor_case1"``)."""
    rows = _rows()
    if problem_id not in rows:
        raise ConfigError(
            f"the paper gives no tuning for problem {problem_id!r} (it has {sorted(rows)}); "
            "set the controller's parameters explicitly"
        )
    return dict(rows[problem_id])
