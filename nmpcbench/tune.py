"""Tune controller parameters on one plant object by minimizing a closed-loop criterion.

The mean criterion (default ISE, ``sum`` convention) over a few seeds is minimized over a
search space (:mod:`nmpcbench.plugins.space`: log-scaled for positive float ranges) by a
sampler of :mod:`nmpcbench.study.samplers` (default here: differential evolution, as before);
a diverged run costs ``penalty``. The evaluation seeds default to 10000, 10001, 10002
(:data:`TUNING_FIRST_SEED` on): no shipped study runs them (studies use seeds from 0, their
baselines base seeds up to a few thousand), so tuned parameters are never scored on the
noise they were tuned on. Studies tune with ``[study.tuning]`` (:mod:`nmpcbench.study.tuning`,
on the study's executor), and so does ``nmpcbench tune``; this function is the same search for
a :class:`Plant` built in Python, evaluated in this process. The paper tuned its PID gains
with an ant colony method (TCACS) for minimum ISE; this is the same objective with a standard
global optimizer.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.model import Plant
from nmpcbench.core.simulate import simulate
from nmpcbench.plugins.registry import controller_class, create_controller
from nmpcbench.plugins.space import parse_space
from nmpcbench.study.samplers import mean_score, search

#: first evaluation seed of tuning (the seeds of ``tune`` and ``nmpcbench tune``)
TUNING_FIRST_SEED = 10_000


@dataclass(frozen=True)
class TuneResult:
    """The best parameters, their mean criterion over ``seeds`` and the candidates evaluated."""

    params: dict[str, Any]
    value: float
    n_evaluations: int
    seeds: tuple[int, ...]
    metric: str


def tune(
    plant: Plant,
    controller: str,
    space: Mapping[str, tuple[float, float]],
    *,
    fixed: Mapping[str, Any] | None = None,
    seeds: Sequence[int] = (TUNING_FIRST_SEED, TUNING_FIRST_SEED + 1, TUNING_FIRST_SEED + 2),
    metric: str = "ISE",
    convention: str = "sum",
    maxiter: int = 25,
    popsize: int = 10,
    candidates: int | None = None,
    sampler: str = "de",
    seed: int = 0,
    penalty: float = 1e9,
    progress: Callable[[int, float], None] | None = None,
) -> TuneResult:
    """Search ``space`` (name -> (low, high)) for the controller parameters minimizing the mean
    ``metric`` over ``seeds``, with ``candidates`` parameter sets (default ``popsize x
    len(space) x (maxiter + 1)``, what differential evolution evaluated before)."""
    if not space:
        raise ConfigError("tune: give at least one parameter range")
    cls: Any = controller_class(controller)
    dims = parse_space(cls.Config, {k: list(v) for k, v in space.items()}, "tune")
    fixed = dict(fixed or {})

    def cost(batch: list[dict[str, Any]]) -> list[float]:
        out = []
        for params in batch:
            vals = []
            for s in seeds:
                run = simulate(plant, create_controller(controller, {**fixed, **params}), s)
                v = evaluate(run, convention)[metric]
                vals.append(v if run.status == "ok" else float("nan"))
            out.append(mean_score(vals, penalty))
        return out

    n = candidates or popsize * len(dims) * (maxiter + 1)
    found = search(dims, cost, n, sampler=sampler, seed=seed, progress=progress)
    return TuneResult(found.params, found.value, found.evaluated, tuple(seeds), metric)
