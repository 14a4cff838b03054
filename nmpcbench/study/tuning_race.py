"""Exact racing of tuning candidates under a ``success+`` metric (``[study.tuning] racing``).

A ``success+`` score (:func:`nmpcbench.study.tuning_metric.candidate_score`) is the number of
failed tuning seeds plus a mean in [0, 1]: a candidate whose failures so far already exceed
the best complete score seen (the incumbent) cannot win, whatever its remaining seeds give.
So a batch of candidates is run seed by seed, in rounds (each round one batch of runs on the
study's executor), and after each round a candidate whose failures exceed the incumbent is
stopped: its remaining seeds are not run. The incumbent is the best complete score of the
earlier batches (the start point's included), so the decisions depend on the results alone,
never on the executor or the number of workers.

Exact: for the same candidate sequence the best candidate is the one found without racing.
A stopped candidate's true score is >= its failures > the incumbent >= the best complete
score, and the score it is given (:func:`candidate_score` of the seeds it ran, its failures
plus their mean; the sampler is told it) is > the incumbent too; every other candidate's
score is the complete one. So the minimum, and the first candidate reaching it, are the
same. (What the sampler asks next may differ, as it is told a partial score.)

The first batch has no incumbent (unless the untuned start point ran before it), so it runs
every seed: a small ``batch`` lets racing start early.

The budget counts the runs actually made: :meth:`Race.room` allows as many candidates next as
could still run every seed, so the runs saved buy more candidates, and no cell exceeds the
budget (fewer than ``len(seeds)`` runs of it stay unspent, as without racing).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from nmpcbench.study.samplers import Params
from nmpcbench.study.tuning_metric import candidate_score, success_aware

Score = dict[str, Any]
#: the runs of a list of (candidate, seed) pairs on the executor, results in order
RunPairs = Callable[[list[tuple[Params, int, int]]], list[Score]]


def failures(scores: Sequence[Score]) -> int:
    """The runs among ``scores`` that did not succeed (each one adds 1 to a success+ score)."""
    return sum(s.get("outcome") != "success" for s in scores)


class Race:
    """A tuning objective over a budget of runs that stops hopeless candidates early.

    Args:
        run: evaluates (candidate, its index in the batch, seed) triples, results in order.
        seeds: the tuning seeds, run in this order (one round each).
        budget: closed-loop runs the cell may make in all.
        metric: a ``success+`` metric (racing needs it).
        penalty: the metric's penalty (unused by ``success+``; passed through).
    """

    def __init__(self, run: RunPairs, seeds: Sequence[int], budget: int, metric: str,
                 penalty: float) -> None:
        if not success_aware(metric):
            raise ValueError(f"racing needs a success+ metric, not {metric!r}")
        self.run, self.seeds, self.budget = run, tuple(seeds), budget
        self.metric, self.penalty = metric, penalty
        self.incumbent = math.inf  # the best complete score so far
        self.runs = 0  # closed-loop runs made
        self.pruned = 0  # candidates stopped before their last seed
        self.pruned_runs = 0  # the runs they did not make

    def room(self) -> int:
        """Candidates the next batch may hold: each must be able to run every seed."""
        return (self.budget - self.runs) // len(self.seeds)

    def __call__(self, batch: list[Params]) -> list[float]:
        """The scores of ``batch`` (in order), its candidates raced seed by seed."""
        k = len(self.seeds)
        got: list[list[Score]] = [[] for _ in batch]
        alive = list(range(len(batch)))
        for r, seed in enumerate(self.seeds):
            results = self.run([(batch[j], j, seed) for j in alive])
            self.runs += len(alive)
            for j, res in zip(alive, results, strict=True):
                got[j].append(res)
            if r < k - 1:  # stop those that can no longer beat the incumbent
                alive = [j for j in alive if failures(got[j]) <= self.incumbent]
        values = [candidate_score(g, self.metric, self.penalty) for g in got]
        for g, value in zip(got, values, strict=True):
            if len(g) < k:
                self.pruned += 1
                self.pruned_runs += k - len(g)
            else:
                self.incumbent = min(self.incumbent, value)
        return values
