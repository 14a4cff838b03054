"""Optimizers of a tuning search, each asking for candidates in batches and told their scores.

Every sampler searches the same space (:class:`nmpcbench.plugins.space.Dimension` tuples) for
a number of candidates (fixed, or as many as a budget of runs allows: ``room``), calling
``objective(batch)`` with a list of parameter dicts and receiving their scores in the same
order. The batches depend only on the sampler, its seed
and the scores told, never on how (or where) a batch is evaluated, so a tuning run gives the
same parameters serially, on local processes or on Dask.

Samplers (``[study.tuning] sampler``):

- ``"tpe"``: Optuna's tree-structured Parzen estimator (seeded), batches of ``batch``
  candidates asked before any of them is told (Optuna's ask-and-tell interface);
- ``"de"``: scipy's differential evolution on the unit cube, one batch per generation
  (``updating = "deferred"``), population ``popsize x d`` sized to the budget;
- ``"sobol"``: a scrambled Sobol sequence (scipy.stats.qmc), pure space-filling search: the
  reference the other two must beat.

The winner of ``benchmarks/tuning_optimizers.py`` is :data:`DEFAULT_SAMPLER`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.plugins.space import Dimension, decode

SAMPLERS = ("tpe", "de", "sobol")
DEFAULT_SAMPLER = "tpe"

Params = dict[str, Any]
Objective = Callable[[list[Params]], list[float]]


@dataclass(frozen=True)
class Search:
    """A finished search: the best parameters, their score, and every candidate in order."""

    params: Params
    value: float
    evaluated: int
    history: tuple[tuple[Params, float], ...]


class _Spent(Exception):
    """The budget is used up (ends scipy's loop from inside its map)."""


class _Log:
    """Counts candidates against the budget and keeps every score."""

    def __init__(self, objective: Objective, candidates: int,
                 progress: Callable[[int, float], None] | None,
                 room: Callable[[], int] | None = None) -> None:
        self.objective, self.candidates, self.progress = objective, candidates, progress
        self.room = room
        self.history: list[tuple[Params, float]] = []

    @property
    def left(self) -> int:
        """Candidates the budget allows next (``room``, else the count not yet evaluated)."""
        if self.room is not None:
            return max(0, self.room())
        return self.candidates - len(self.history)

    def __call__(self, batch: list[Params]) -> list[float]:
        batch = batch[: self.left]
        values = [float(v) for v in self.objective(batch)] if batch else []
        self.history += list(zip(batch, values, strict=True))
        if self.progress is not None and self.history:
            self.progress(len(self.history), min(v for _, v in self.history))
        return values

    def result(self) -> Search:
        if not self.history:
            raise ConfigError("tuning: no candidate was evaluated; give a larger budget")
        i = int(np.argmin([v for _, v in self.history]))  # the first of equal bests
        params, value = self.history[i]
        return Search(params, value, len(self.history), tuple(self.history))


def _tpe(dims: Sequence[Dimension], log: _Log, seed: int, batch: int) -> None:
    try:
        import optuna
    except ImportError:
        raise ConfigError("sampler 'tpe' needs Optuna: pip install optuna (or use sampler = "
                          "'de')") from None
    from optuna.distributions import (
        BaseDistribution,
        CategoricalDistribution,
        FloatDistribution,
        IntDistribution,
    )

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    dist: dict[str, BaseDistribution] = {}
    for d in dims:
        if d.kind == "choice":
            dist[d.name] = CategoricalDistribution(d.choices)
        elif d.kind == "int":
            dist[d.name] = IntDistribution(int(d.low), int(d.high))
        else:
            dist[d.name] = FloatDistribution(d.low, d.high, log=d.log)
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(10, max(2, log.left
                                                                                 // 4)))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    for params, value in log.history:  # the start point, evaluated before the search
        try:
            study.add_trial(optuna.trial.create_trial(params=params, distributions=dist,
                                                      value=value))
        except ValueError:  # outside the space: TPE is not told, the result still compares
            pass
    while log.left > 0:
        trials = [study.ask(dist) for _ in range(min(batch, log.left))]
        values = log([dict(t.params) for t in trials])
        for t, v in zip(trials, values, strict=True):
            study.tell(t, v)


def _de(dims: Sequence[Dimension], log: _Log, seed: int, batch: int) -> None:
    from scipy.optimize import differential_evolution

    d = len(dims)
    popsize = max(1, min(15, log.left // (5 * d)))  # about five generations at least

    def cost(z: np.ndarray) -> float:  # never called: the map below evaluates the batch
        raise AssertionError

    def batch_map(fn: Callable, points: Any) -> list[float]:
        batch = [decode(dims, z) for z in points]
        values: list[float] = []
        while len(values) < len(batch) and log.left > 0:  # a generation larger than the
            values += log(batch[len(values):])  # room asked for: the rest as room allows
        if len(values) < len(batch) or log.left <= 0:
            raise _Spent
        return values

    try:
        differential_evolution(cost, [(0.0, 1.0)] * d, popsize=popsize, maxiter=10**6,
                               seed=seed, polish=False, tol=-1.0, atol=0.0,  # never
                               updating="deferred", workers=batch_map)  # "converged": spend it all
    except _Spent:
        pass


def _sobol(dims: Sequence[Dimension], log: _Log, seed: int, batch: int) -> None:
    from scipy.stats import qmc

    engine = qmc.Sobol(len(dims), scramble=True, seed=seed)
    while log.left > 0:  # the sequence continued batch by batch: the same points as at once
        with warnings.catch_warnings():  # any count, not only a power of 2 (balance)
            warnings.simplefilter("ignore", UserWarning)
            points = engine.random(min(batch, log.left))
        log([decode(dims, z) for z in points])


_RUN = {"tpe": _tpe, "de": _de, "sobol": _sobol}


def search(dims: Sequence[Dimension], objective: Objective, candidates: int, *,
           sampler: str = DEFAULT_SAMPLER, seed: int = 0, batch: int = 8,
           progress: Callable[[int, float], None] | None = None,
           start: Params | None = None, room: Callable[[], int] | None = None) -> Search:
    """Minimize ``objective`` over ``dims`` with ``candidates`` evaluations (or as many as
    ``room`` allows).

    Args:
        dims: the searched parameters.
        objective: scores of a batch of parameter dicts, in order (lower is better; finite).
        candidates: parameter sets evaluated in all (>= 1); with ``room``, the number
            planned, which only sizes the samplers' start (TPE's random trials, DE's
            population).
        sampler: one of :data:`SAMPLERS`.
        seed: the sampler's seed.
        batch: candidates asked per batch (``tpe``, ``sobol``; ``de`` asks a generation).
        progress: called with (candidates evaluated, best score) after each batch.
        start: the controller's untuned parameters, evaluated first as one of the
            ``candidates`` (so tuning never returns worse than them on the tuning seeds); TPE
            is told its score, the others only compare against it.
        room: how many candidates the budget allows next, asked before every batch (a
            budget of runs whose candidates cost unequal numbers of runs:
            :mod:`nmpcbench.study.tuning_race`); the search ends when it is 0.
    """
    if sampler not in _RUN:
        raise ConfigError(f"sampler {sampler!r}: use one of {list(SAMPLERS)}")
    if candidates < 1 or batch < 1:
        raise ConfigError(f"tuning: candidates = {candidates}, batch = {batch}: give >= 1")
    log = _Log(objective, candidates, progress, room)
    if start is not None and log.left > 0:
        log([dict(start)])
    if log.left > 0:
        _RUN[sampler](dims, log, seed, batch)
    return log.result()


def mean_score(values: Sequence[float], penalty: float) -> float:
    """The mean of one candidate's per-seed criteria, a non-finite one counted as ``penalty``."""
    return float(np.mean([v if math.isfinite(v) else penalty for v in values]))
