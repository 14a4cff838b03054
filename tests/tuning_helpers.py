"""A tiny tuned study (one PID cell on the cart and spring) for the tuning tests."""

import json
import textwrap
from pathlib import Path

TINY = """
[study]
name = "tiny"
runs = 2
seed = 0
[study.tuning]
{tuning}
[[variant]]
label = "cart"
plant = "cart_spring"
case = "6s"
duration = {duration}
{band}
[[controller]]
label = "PID"
name = "pid"
params = {{ ki = 0.5, estimator = "true" }}
tune = {{ kp = [0.05, 5.0], kd = [0.05, 5.0] }}
"""


def tiny_study(path: Path, duration: float, band: float | None = None,
               **tuning: str | int | bool | list[int]) -> Path:
    """Write the tiny study to ``path`` with ``[study.tuning]`` keys ``tuning`` (e.g.
    ``sampler="tpe"``, ``racing=True``; by default budget 8, seeds 10000-10001, batch 2), the
    variant's ``duration`` (s) and success ``band`` (m; None: the plant's); returns the
    path."""
    keys = {"budget": 8, "seeds": [10000, 10001], "batch": 2, **tuning}
    lines = "\n".join(f"{k} = {json.dumps(v)}" for k, v in keys.items())
    extra = "" if band is None else f"band = [{band}]"
    path.write_text(textwrap.dedent(TINY.format(tuning=lines, duration=duration, band=extra)))
    return path
