"""Reading the tuning parts of a study file: ``[study.tuning]`` and a controller's ``tune``.

Checked at load, before anything runs: the tuning seeds never overlap the evaluation seeds
``seed .. seed + runs - 1`` (tuned parameters are not scored on the noise they were tuned
on), the metric is a criterion or a ``success+`` one (``racing``, on by default for those,
needs one), every tuned key is a tunable field
of the controller's Config with a non-empty range, a tuned key is not also fixed in
``params`` or swept, and ``tune`` needs ``[study.tuning]`` (which says the budget).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from nmpcbench.core.errors import ConfigError
from nmpcbench.plugins import registry
from nmpcbench.plugins.params import build, suggest
from nmpcbench.plugins.space import declared_space, parse_space
from nmpcbench.study.schema import TuningTable
from nmpcbench.study.spec import Tuning
from nmpcbench.study.tuning_metric import METRICS, racing_for


def read_tuning(path: str, raw: Any, seed: int, runs: int) -> Tuning:
    """``[study.tuning]`` of the study file ``path``, checked against its evaluation seeds."""
    where = f"{path}: study.tuning"
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: must be a table, got {raw!r}; write [study.tuning] with "
                          "budget = ...")
    t = build(TuningTable, raw, where, noun="key", sep=".")
    if t.metric not in METRICS:
        raise ConfigError(f"{where}.metric = {t.metric!r}: not a tuning metric"
                          f"{suggest(t.metric, list(METRICS))}; use one of {list(METRICS)}")
    racing = racing_for(t.metric, t.racing, f"{where}.racing = true",
                        f"use metric = \"success+{t.metric}\" or drop racing")
    seeds = t.seed_list
    last = seed + runs - 1
    clash = sorted(s for s in seeds if seed <= s <= last)
    if clash:
        span = f"{clash[0]}..{clash[-1]}" if len(clash) > 1 else str(clash[0])
        raise ConfigError(f"{where}.seeds: {span} overlap the evaluation seeds {seed}..{last}"
                          "; tune on seeds apart from them, e.g. seeds = { start = "
                          f"{max(10_000, last + 1)}, count = {len(seeds)} }}")
    return Tuning(budget=t.budget, seeds=seeds, metric=t.metric, sampler=t.sampler,
                  sampler_seed=t.sampler_seed, batch=t.batch, penalty=t.penalty, racing=racing)


def tune_space(path: str, where: str, name: str, tune: Any, params: Mapping[str, Any],
               sweep: Mapping[str, Any]) -> tuple[dict[str, Any], ...]:
    """The searched dimensions (JSON form) of a controller table's ``tune`` key."""
    at = f"{path}: {where}.tune"
    cls: Any = registry.controller_class(name)
    if tune == "default":
        dims = declared_space(cls, at)
    elif isinstance(tune, Mapping):
        dims = parse_space(cls.Config, tune, at)
    else:
        raise ConfigError(f"{at} = {tune!r}: write tune = \"default\" (the controller's "
                          "declared space) or a table of ranges, e.g. tune = { kp = [0.5, 50] }")
    for d in dims:
        for what, keys in (("params", params), ("sweep", sweep)):
            if d.name in keys:
                raise ConfigError(f"{at}.{d.name}: also given in {what}; a tuned parameter "
                                  "is chosen by the tuning, keep one")
    return tuple(d.describe() for d in dims)


def check_untuned(path: str, where: str, tune: tuple[dict[str, Any], ...],
                  params: Mapping[str, Any]) -> None:
    """A variant's parameters of a controller may not fix what the tuning chooses."""
    for d in tune:
        if d["name"] in params:
            raise ConfigError(f"{path}: {where}.{d['name']}: the controller tunes it; drop "
                              "it here or from the controller's tune")


def need_tuning(path: str, labels: list[str]) -> ConfigError:
    """The error for ``tune`` keys in a study without ``[study.tuning]``."""
    return ConfigError(f"{path}: controller {labels[0]!r}: tune is given but the study has no "
                       "[study.tuning] table; add one with the budget, e.g. [study.tuning] "
                       "budget = 60")
