"""The validated, frozen form of a study (built by :func:`nmpcbench.study.load.load_study`).

A results folder keeps a JSON copy (``study.json``, :meth:`Study.to_json`) so that tables and
figures can be made from the folder alone.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class ControllerSpec:
    """A controller of the study: registry ``name``, its ``params`` (validated by its Config),
    and for sweeps the swept parameter ``sweep_key`` and its value."""

    label: str
    name: str
    params: dict[str, Any]
    sweep_key: str | None = None
    sweep_value: Any = None
    base_label: str = ""
    tune: tuple[dict[str, Any], ...] = ()  # searched parameters (plugins.space.Dimension)
    model: dict[str, Any] = field(default_factory=dict)  # prediction model (schema.model_choice)


@dataclass(frozen=True)
class Tuning:
    """``[study.tuning]``, validated: ``budget`` closed-loop runs per tuned controller and
    variant on ``seeds`` (apart from the evaluation seeds), the mean ``metric`` minimized
    (``penalty`` for a diverged run), by ``sampler`` seeded with ``sampler_seed``; with
    ``racing`` a candidate's seeds run one round at a time and it stops once it cannot win
    (:mod:`nmpcbench.study.tuning_race`)."""

    budget: int
    seeds: tuple[int, ...]
    metric: str
    sampler: str
    sampler_seed: int
    batch: int
    penalty: float
    racing: bool = False  # success+ only: stop a candidate that can no longer win

    @property
    def candidates(self) -> int:
        """Parameter sets evaluated per tuned cell, each running every seed (with racing the
        least number: a stopped candidate leaves runs for more)."""
        return self.budget // len(self.seeds)

    def seeds_text(self) -> str:
        """``10000-10009`` for a contiguous range, else the list."""
        s = self.seeds
        if len(s) > 1 and s == tuple(range(s[0], s[0] + len(s))):
            return f"{s[0]}-{s[-1]}"
        return ", ".join(map(str, s))


@dataclass(frozen=True)
class Tuned:
    """The tuned parameters of one (variant, controller) cell and their mean score, the
    candidates tried, the closed-loop runs made and, with racing, the candidates stopped
    early and the runs they did not make."""

    variant: str
    controller: str
    params: dict[str, Any]
    value: float
    candidates: int
    runs: int = 0
    pruned: int = 0
    pruned_runs: int = 0


@dataclass(frozen=True)
class PaperRows:
    """The paper's values for one comparison: controller name -> {criterion: value}, and which
    of our controller labels each corresponds to."""

    source: str
    rows: dict[str, dict[str, float]]
    ours: dict[str, str]  # our label -> paper controller name


@dataclass(frozen=True)
class Variant:
    """One comparison: a plant variant and the controllers run on it.

    ``mismatch`` (parameter -> its law, as a one-key table) and ``disturbances`` (one table
    each) are the validated tables of the study file, in the JSON form runs are keyed by
    (:mod:`nmpcbench.core.mismatch`, :mod:`nmpcbench.core.disturbance`)."""

    label: str
    plant: str
    case: str | None
    noise: str
    overrides: dict[str, Any]
    band: tuple[float, ...] | None
    controllers: tuple[str, ...]
    controller_params: dict[str, dict[str, Any]]
    paper: PaperRows | None
    mismatch: dict[str, dict[str, Any]] = field(default_factory=dict)
    disturbances: tuple[dict[str, Any], ...] = ()
    tail: float = 0.25  # success: band over this end fraction of each plateau (1 - allowance)

    @property
    def allowance(self) -> float:
        """Settling allowance of the success test, a fraction of each plateau."""
        return 1.0 - self.tail

    @property
    def preview(self) -> int | None:
        """Samples of future reference shown to every controller (None: not declared)."""
        p = self.overrides.get("preview")
        return None if p is None else int(p)


@dataclass(frozen=True)
class Study:
    """A validated study (see the module docstring for the file format)."""

    name: str
    path: str
    description: str
    runs: int
    seed: int
    convention: str
    reference: tuple[str, ...]  # labels paired differences are taken to (may be empty)
    tail: float
    imports: tuple[str, ...]
    figures: tuple[str, ...]
    bootstrap: int
    confidence: float
    variants: tuple[Variant, ...]
    controllers: tuple[ControllerSpec, ...]
    tuning: Tuning | None = None
    tuned: tuple[Tuned, ...] = ()  # filled by the tuning phase (nmpcbench.study.tuning)

    def controller(self, label: str) -> ControllerSpec:
        return next(c for c in self.controllers if c.label == label)

    @staticmethod
    def build(study: Mapping[str, Any], variants: Sequence[Mapping[str, Any]],
              controllers: Sequence[Mapping[str, Any]], *, base: str | Path = ".",
              build: bool = True, force: bool = False) -> Study:
        """A study built in Python from the tables a study file holds, validated as a file is
        (:func:`nmpcbench.study.load.study_from_tables`), e.g.
        ``nb.Study.build({"name": "mine", "runs": 10}, [{"label": "CSTR", "plant": "cstr"}],
        [{"label": "PID", "name": "pid"}])``."""
        from nmpcbench.study.load import study_from_tables

        return study_from_tables(study, variants, controllers, base=base, build=build,
                                 force=force)

    def to_json(self) -> dict[str, Any]:
        """A JSON-friendly copy, written beside the results so that a folder is self-contained."""
        return asdict(self)

    @staticmethod
    def from_json(data: Mapping[str, Any]) -> Study:
        d = dict(data)
        d["variants"] = tuple(
            Variant(**{**v, "band": None if v["band"] is None else tuple(v["band"]),
                       "controllers": tuple(v["controllers"]),
                       "disturbances": tuple(v.get("disturbances", ())),
                       "paper": None if v["paper"] is None else PaperRows(**v["paper"])})
            for v in d["variants"])
        d["controllers"] = tuple(ControllerSpec(**{**c, "tune": tuple(c.get("tune", ()))})
                                 for c in d["controllers"])
        if d.get("tuning") is not None:
            d["tuning"] = Tuning(**{**d["tuning"], "seeds": tuple(d["tuning"]["seeds"])})
        d["tuned"] = tuple(Tuned(**t) for t in d.get("tuned", ()))
        for key in ("imports", "figures"):
            d[key] = tuple(d.get(key, ()))
        ref = d.get("reference")  # a string or null in folders written before lists
        d["reference"] = (ref,) if isinstance(ref, str) else tuple(ref or ())
        return Study(**d)


def slug(label: str) -> str:
    """A file-name-safe form of a label (``"NMPC+EKF"`` -> ``"nmpc-ekf"``)."""
    return re.sub(r"[^a-z0-9.=]+", "-", label.lower()).strip("-") or "x"
