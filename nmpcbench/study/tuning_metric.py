"""The score of one tuning candidate: the mean of a criterion, or failures first.

``[study.tuning] metric`` names one of two kinds:

- a criterion (``"ISE"``, the default, ``"IAE"``, ``"ITSE"``, ``"ITAE"``): the mean over the
  candidate's tuning seeds, a run that diverged, errored or has a non-finite criterion
  counted as ``penalty``;
- ``"success+C"`` for a criterion C (e.g. ``"success+ISE"``): failures first, then C. The
  score is ``n_failed + mean_i C_i / (C_i + C_edge)`` over the candidate's seeds i, where
  ``n_failed`` counts the runs whose outcome is not ``success`` (off target, constraint,
  diverged, error) and ``C_edge`` is the criterion of a run whose error sits on the success
  band's edge at every sample (:func:`band_edge`: the same for every candidate of a cell).
  A run without a finite criterion (or a cell without a band edge) counts 1 there, any
  other run less than 1: the second term lies in [0, 1], and is 1 only when no run of the
  candidate has a finite criterion (every seed diverged, say: 3 failed seeds score 4). So a
  candidate with one more failed seed never scores better, whatever the criteria; among
  candidates with as many failures, the squashed criterion orders them (0.5 is a mean error
  of one band width).

The criterion's unit does not enter the ``success+`` score: it is a number of failed seeds
plus a fraction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from nmpcbench.core.errors import ConfigError
from nmpcbench.core.metrics import CRITERIA, criteria
from nmpcbench.core.plant_info import PlantInfo

SUCCESS = "success+"
#: every metric ``[study.tuning]`` accepts
METRICS: tuple[str, ...] = (*CRITERIA, *(SUCCESS + c for c in CRITERIA))


def criterion_of(metric: str) -> str:
    """The criterion a metric averages or squashes (``"success+ISE"`` -> ``"ISE"``)."""
    return metric.removeprefix(SUCCESS)


def success_aware(metric: str) -> bool:
    """Whether ``metric`` counts failed runs first (``success+...``)."""
    return metric.startswith(SUCCESS)


def racing_for(metric: str, racing: bool | None, where: str, fix: str) -> bool:
    """Whether a tuning with ``metric`` races its candidates (:mod:`nmpcbench.study.tuning_race`):
    ``racing`` as given, None = on for a ``success+`` metric and off otherwise. Racing on a
    plain criterion is a ConfigError naming ``where`` and ``fix``: it stops a candidate by its
    failed seeds, which only a ``success+`` score counts."""
    on = success_aware(metric) if racing is None else bool(racing)
    if on and not success_aware(metric):
        raise ConfigError(f"{where}: racing needs a success+ metric (it stops a candidate once "
                          f"its failed seeds exceed the best score), not {metric!r}; {fix}")
    return on


def describe(metric: str) -> str:
    """How a caption names the metric: ``"mean ISE"``, ``"failed seeds first, then ISE"``."""
    if success_aware(metric):
        return f"failed seeds first, then {criterion_of(metric)}"
    return f"mean {metric}"


def band_edge(info: PlantInfo, t: np.ndarray, convention: str,
              band: Sequence[float] | None = None,
              columns: Sequence[int] | None = None) -> dict[str, float]:
    """Each criterion of a run whose tracking error equals the success band at every sample
    of ``t`` (s), in the report's unit (``band``: the variant's, else the plant's; a
    controlled state without a band (inf) left out; ``columns``: the variant's ``criteria``
    columns). NaN when no controlled state has a band."""
    b = np.asarray(info.success_band if band is None else band, dtype=float)
    e = np.abs(b * np.asarray(info.report_scale, dtype=float))
    if columns is not None:
        e = e[list(columns)]
    e = e[np.isfinite(e)]
    t = np.asarray(t, dtype=float)
    if e.size == 0 or len(t) < 2:
        return {c: float("nan") for c in CRITERIA}
    return criteria(np.broadcast_to(e, (len(t), e.size)), t, float(t[1] - t[0]), convention)


def run_value(score: dict[str, Any], criterion: str) -> float:
    """A tuning run's criterion: NaN unless the run ended ``ok`` with a finite one."""
    if score.get("status") != "ok":
        return float("nan")
    value = score.get("metrics", {}).get(criterion)
    return float(value) if isinstance(value, int | float) else float("nan")


def candidate_score(scores: Sequence[dict[str, Any]], metric: str, penalty: float) -> float:
    """One candidate's score from its runs' ``scores`` (each ``status``, ``outcome``,
    ``metrics`` and, for ``success+``, ``edge``: :func:`band_edge`); lower is better."""
    crit = criterion_of(metric)
    values = [run_value(s, crit) for s in scores]
    if not success_aware(metric):
        return float(np.mean([v if math.isfinite(v) else penalty for v in values]))
    failed = sum(s.get("outcome") != "success" for s in scores)
    squashed = []
    for s, v in zip(scores, values, strict=True):
        edge = s.get("edge", {}).get(crit, float("nan"))
        ok = math.isfinite(v) and v >= 0 and math.isfinite(edge) and edge > 0
        squashed.append(v / (v + edge) if ok else 1.0)
    return float(failed + np.mean(squashed))


def failed_seeds(value: float) -> int:
    """The failed tuning seeds in a ``success+`` score (:func:`candidate_score`): its integer
    part, but one less where the score is a whole number > 0 (every run without a finite
    criterion: the second term is 1)."""
    n = math.floor(value)
    return n - 1 if n == value and n > 0 else n
