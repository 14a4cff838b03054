"""The tables of a study file as typed dataclasses: the schema, read with the same validator as
controller and plant parameters (:func:`nmpcbench.plugins.params.build`), so unknown keys, wrong
types, non-finite numbers and missing keys fail alike everywhere, naming the file and the key.

Only what a table says by itself is checked here (types, ranges); what needs the registry or the
other tables (names, labels, the paper's rows) is checked in :mod:`nmpcbench.study.config`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from nmpcbench.core.errors import ConfigError

Figure = Literal["trajectories", "rmse_runs", "sensitivity", "compute_time"]
FIGURES: tuple[Figure, ...] = ("trajectories", "rmse_runs", "sensitivity", "compute_time")


class FieldError(ConfigError):
    """A value of the right type outside its range; the reader adds the file and the table."""

    def __init__(self, key: str, value: Any, fix: str) -> None:
        super().__init__(f"{key} = {value!r}: {fix}")
        self.key = key


def _range(ok: bool, key: str, value: Any, fix: str) -> None:
    if not ok:
        raise FieldError(key, value, fix)


#: characters of a study's description, and of a name or label (they go into every table,
#: figure and page: a 10 MB description made 70 MB of outputs)
MAX_DESCRIPTION = 10_000
MAX_LABEL = 200


def _text(key: str, text: str | None, limit: int) -> None:
    if text is not None and len(text) > limit:
        raise FieldError(key, f"{text[:30]}...", f"{len(text)} characters, more than the "
                         f"limit of {limit}; shorten it")
def _success_options(allowance: float | None, preview: int | None) -> None:
    """The success test's options (:mod:`nmpcbench.core.outcome`), where a table sets them."""
    if allowance is not None:
        _range(0 <= allowance < 1, "allowance", allowance,
               "give the settling allowance as a fraction of each plateau in [0, 1), e.g. 0.75")
    if preview is not None:
        _range(preview >= 0, "preview", preview,
               "give the samples of future reference shown to every controller, >= 0")


@dataclass(frozen=True)
class StudyTable:
    """``[study]``: Monte Carlo settings, metric convention, references, outputs."""

    name: str | None = None
    description: str = ""
    runs: int = 1
    seed: int = 0
    convention: Literal["sum", "integral"] = "sum"
    reference: str | tuple[str, ...] | None = None
    tail: float | None = None
    allowance: float | None = None
    preview: int | None = None
    paper_values: str | None = None
    imports: tuple[str, ...] = ()
    figures: tuple[Figure, ...] = FIGURES
    bootstrap: int = 2000
    confidence: float = 0.95

    def __post_init__(self) -> None:
        _text("name", self.name, MAX_LABEL)
        _text("description", self.description, MAX_DESCRIPTION)
        for ref in self.references:
            _text("reference", ref, MAX_LABEL)
        _range(self.runs >= 1, "runs", self.runs, "give at least 1 run per cell")
        _range(self.seed >= 0, "seed", self.seed, "give a base seed >= 0")
        if self.tail is not None:
            _range(0 < self.tail <= 1, "tail", self.tail,
                   "give the fraction of each plateau that must lie in the band, in (0, 1]")
            _range(self.allowance is None, "tail", self.tail,
                   "give either tail or allowance (= 1 - tail), not both")
        _success_options(self.allowance, self.preview)
        _range(self.bootstrap >= 100, "bootstrap", self.bootstrap,
               "give at least 100 bootstrap resamples")
        _range(0.5 <= self.confidence < 1, "confidence", self.confidence,
               "give a confidence level in [0.5, 1), e.g. 0.95")

    @property
    def settling_allowance(self) -> float:
        """The settling allowance of the success test (fraction of a plateau): ``allowance``,
        else ``1 - tail``, else 0.75 (the band over the last quarter of every plateau)."""
        if self.allowance is not None:
            return self.allowance
        return 0.75 if self.tail is None else 1.0 - self.tail

    @property
    def references(self) -> tuple[str, ...]:
        if self.reference is None:
            return ()
        return (self.reference,) if isinstance(self.reference, str) else self.reference


@dataclass(frozen=True)
class TuningTable:
    """``[study.tuning]``: every controller with a ``tune`` key is tuned before the runs, with
    the same ``budget`` of closed-loop runs on the same held-out ``seeds`` (a list, or
    ``{ start = 10000, count = 3 }``), for the lowest mean ``metric`` (a diverged or non-finite
    run scores ``penalty``); ``sampler`` and its ``sampler_seed``, ``batch`` candidates asked
    at a time (:mod:`nmpcbench.study.samplers`); ``racing`` stops a candidate whose failed
    seeds exceed the best score (``success+`` metrics only, and their default:
    :mod:`nmpcbench.study.tuning_race`)."""

    budget: int
    seeds: tuple[int, ...] | dict[str, int] = field(
        default_factory=lambda: {"start": 10_000, "count": 3})
    metric: str = "ISE"
    sampler: Literal["tpe", "de", "sobol"] = "tpe"
    sampler_seed: int = 0
    batch: int = 8
    penalty: float = 1e9
    racing: bool | None = None  # None: on for a success+ metric, off otherwise

    def __post_init__(self) -> None:
        _range(self.budget >= 1, "budget", self.budget,
               "give the closed-loop runs per tuned controller and variant, >= 1")
        _range(self.batch >= 1, "batch", self.batch, "give the candidates asked at a time, >= 1")
        _range(self.penalty > 0, "penalty", self.penalty,
               "give the score of a diverged run, > 0 (1e9 by default)")
        seeds = self.seed_list
        _range(len(seeds) > 0 and min(seeds) >= 0, "seeds", self.seeds,
               "give seeds >= 0 as a list or { start = 10000, count = 3 }")
        _range(len(set(seeds)) == len(seeds), "seeds", self.seeds, "give each seed once")
        _range(self.budget >= len(seeds), "budget", self.budget,
               f"a candidate costs one run per seed: give a budget >= {len(seeds)} (the "
               "number of seeds)")

    @property
    def seed_list(self) -> tuple[int, ...]:
        if isinstance(self.seeds, dict):
            if (set(self.seeds) != {"start", "count"} or not all(
                    isinstance(v, int) and not isinstance(v, bool) for v in self.seeds.values())
                    or self.seeds["count"] < 1):
                raise FieldError("seeds", self.seeds, "write { start = 10000, count = 3 } "
                                 "(count >= 1) or a list of seeds")
            return tuple(range(self.seeds["start"], self.seeds["start"] + self.seeds["count"]))
        return tuple(self.seeds)


@dataclass(frozen=True)
class PaperTable:
    """``[variant.paper]``: which rows of the paper's table stand beside this comparison."""

    problem: str
    horizon: float
    rows: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class VariantTable:
    """``[[variant]]``: one comparison, a plant variant and the controllers run on it.

    ``mismatch``: parameter name -> a table read as
    :class:`nmpcbench.core.mismatch.ParameterLaw`; ``disturbances``: tables read as
    :class:`nmpcbench.core.disturbance.Disturbance` (both checked against the plant by the
    config reader)."""

    plant: str
    label: str | None = None
    case: str | None = None
    noise: Literal["gaussian", "uniform"] = "gaussian"
    duration: float | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    band: float | tuple[float, ...] | None = None
    controllers: tuple[str, ...] | None = None
    controller_params: dict[str, Any] = field(default_factory=dict)
    paper: dict[str, Any] | None = None
    mismatch: dict[str, Any] = field(default_factory=dict)
    disturbances: tuple[dict[str, Any], ...] = ()
    allowance: float | None = None
    preview: int | None = None
    criteria: tuple[str, ...] | None = None  # controlled states the criteria use (Plant)

    def __post_init__(self) -> None:
        _text("label", self.label, MAX_LABEL)
        _success_options(self.allowance, self.preview)
        if self.duration is not None:
            _range(self.duration > 0, "duration", self.duration,
                   "give the simulated time in the plant's time unit, > 0")
        if self.band is not None:
            band = (self.band,) if isinstance(self.band, float) else self.band
            _range(len(band) > 0 and min(band) > 0, "band", self.band,
                   "give one positive band or one per controlled state")

    @property
    def band_tuple(self) -> tuple[float, ...] | None:
        if self.band is None:
            return None
        return (self.band,) if isinstance(self.band, float) else tuple(self.band)


@dataclass(frozen=True)
class ControllerTable:
    """``[[controller]]``: a registered controller, its parameters, an optional sweep."""

    name: str
    label: str | None = None
    estimator: str | None = None
    objective: str | dict[str, Any] | None = None  # shorthand for params.objective
    params: dict[str, Any] = field(default_factory=dict)
    sweep: dict[str, Any] = field(default_factory=dict)
    tune: str | dict[str, Any] | None = None  # "default" or name -> range (plugins.space)
    model: dict[str, Any] = field(default_factory=dict)  # the prediction model (model_choice)

    def __post_init__(self) -> None:
        _text("label", self.label, MAX_LABEL)
        model_choice(self.model)


#: the keys of a controller's ``model`` table (degree and scheme: collocation only)
MODEL_KEYS = ("method", "substeps", "degree", "scheme")


def model_choice(model: dict[str, Any]) -> dict[str, Any]:
    """A controller's prediction model, ``{"method": "euler" | "rk4" | "collocation",
    "substeps": n}`` and, for collocation, ``"degree"`` and ``"scheme"`` (defaults filled in:
    :mod:`nmpcbench.core.collocation`): the discretization of the plant its controller and
    estimator predict with (the true plant keeps the scenario's). Empty: the plant's default
    (its own ``discretize()``)."""
    from nmpcbench.core import collocation
    from nmpcbench.core.model import METHODS

    for key in model:
        if key not in MODEL_KEYS:
            raise FieldError("model", model, f"unknown key {key!r}; use {list(MODEL_KEYS)}")
    method = model.get("method", "euler")
    if method not in METHODS:
        raise FieldError("model.method", method, f"use one of {list(METHODS)}")
    sub = model.get("substeps", 1)
    if isinstance(sub, bool) or not isinstance(sub, int) or sub < 1:
        raise FieldError("model.substeps", sub, "give an integer >= 1")
    extra: dict[str, Any] = {k: model[k] for k in ("degree", "scheme") if k in model}
    if method != "collocation" and extra:
        raise FieldError(f"model.{next(iter(extra))}", next(iter(extra.values())),
                         "only method = \"collocation\" takes degree and scheme")
    if method == "collocation":
        degree = extra.get("degree", collocation.DEFAULT_DEGREE)
        if (isinstance(degree, bool) or not isinstance(degree, int)
                or not 1 <= degree <= collocation.MAX_DEGREE):
            raise FieldError("model.degree", degree,
                             f"give a whole number in 1..{collocation.MAX_DEGREE}")
        scheme = extra.get("scheme", collocation.DEFAULT_SCHEME)
        if scheme not in collocation.SCHEMES:
            raise FieldError("model.scheme", scheme, f"use one of {list(collocation.SCHEMES)}")
        extra = collocation.options(degree, scheme)
    return {"method": method, "substeps": sub, **extra} if model else {}  # one spelling
