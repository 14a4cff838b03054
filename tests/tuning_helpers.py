"""A tiny tuned study (one PID cell on the cart and spring) for the tuning tests."""

import textwrap
from pathlib import Path

TINY = """
[study]
name = "tiny"
runs = 2
seed = 0
[study.tuning]
budget = 8
seeds = [10000, 10001]
batch = 2
{tuning}
[[variant]]
label = "cart"
plant = "cart_spring"
case = "6s"
duration = {duration}
[[controller]]
label = "PID"
name = "pid"
params = {{ ki = 0.5, estimator = "true" }}
tune = {{ kp = [0.05, 5.0], kd = [0.05, 5.0] }}
"""


def tiny_study(path: Path, duration: float, **tuning: str) -> Path:
    """Write the tiny study to ``path`` with ``[study.tuning]`` keys ``tuning`` (strings, e.g.
    ``sampler="tpe"``) and the variant's ``duration`` (s); returns the path."""
    lines = "\n".join(f'{k} = "{v}"' for k, v in tuning.items())
    path.write_text(textwrap.dedent(TINY.format(tuning=lines, duration=duration)))
    return path
