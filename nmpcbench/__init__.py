"""nmpcbench: reproducible comparison of non-linear MPC on stochastic plants.

``import nmpcbench as nb`` gives the public API: define a plant (:class:`Plant`,
:class:`Signal`, :class:`NoiseModel`, :class:`Reference`, :class:`Constraint`,
:class:`FailureMode`, :class:`PlantEntry`), write a controller or estimator against the
:class:`Controller` / :class:`Estimator` protocols (they receive a :class:`Problem` and answer
with a :class:`Step`; :class:`Estimating` composes an estimator by name), register it, simulate
one closed loop (:class:`Disturbance` on the true plant; the run's :class:`PlantInfo` describes
its plant), or load and run a study (:class:`Study`, :class:`Summary`, :func:`load_results`).

Layers (each imports only those before it): :mod:`nmpcbench.core` (model, noise, set points,
protocols, closed loop, metrics, outcomes) <- :mod:`nmpcbench.compute` (compiled evaluation, the
batched rollout engine) <- :mod:`nmpcbench.plugins` (parameters, registry) <-
:mod:`nmpcbench.study` (study files, runner, records, statistics, baselines) <-
:mod:`nmpcbench.report` (tables, figures) <- the command line (:mod:`nmpcbench.cli`). The
framework names no plant or controller; the shipped ones live in :mod:`nmpcbench.plants` and
:mod:`nmpcbench.controllers` and plug in through entry points like any third-party plugin.
"""

from typing import TYPE_CHECKING, Any

from nmpcbench.core.constraints import Constraint
from nmpcbench.core.disturbance import Disturbance
from nmpcbench.core.errors import ConfigError, MeasurementError, NmpcbenchError
from nmpcbench.core.interfaces import (
    Controller,
    DeclaresSpace,
    Describes,
    Estimator,
    ParticleEstimator,
    Problem,
    Step,
    WeightedCloud,
)
from nmpcbench.core.metrics import evaluate
from nmpcbench.core.model import DiscreteModel, Plant, Signal
from nmpcbench.core.noise import NoiseModel
from nmpcbench.core.outcome import FailureMode, classify
from nmpcbench.core.plant_info import PlantInfo
from nmpcbench.core.reference import Reference
from nmpcbench.core.simulate import ClosedLoop, RunResult, simulate
from nmpcbench.plugins.estimating import Estimating
from nmpcbench.plugins.registry import (
    PlantEntry,
    create_controller,
    create_estimator,
    create_plant,
    register_controller,
    register_estimator,
    register_plant,
)
from nmpcbench.study.load import load_study
from nmpcbench.study.spec import Study
from nmpcbench.study.summary import Summary

if TYPE_CHECKING:  # imported on first use: they need pandas, which takes a while to import
    from nmpcbench.pipeline import run_study
    from nmpcbench.study.results import Results, load_results

__version__ = "0.2.0"

_LAZY = {"Results": "nmpcbench.study.results", "load_results": "nmpcbench.study.results",
         "run_study": "nmpcbench.pipeline"}


def __dir__() -> list[str]:
    return sorted(__all__)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'nmpcbench' has no attribute {name!r}")

__all__ = [
    "ClosedLoop",
    "ConfigError",
    "Constraint",
    "Controller",
    "DeclaresSpace",
    "Describes",
    "DiscreteModel",
    "Disturbance",
    "Estimating",
    "Estimator",
    "FailureMode",
    "MeasurementError",
    "NmpcbenchError",
    "NoiseModel",
    "ParticleEstimator",
    "Plant",
    "PlantEntry",
    "PlantInfo",
    "Problem",
    "Reference",
    "Results",
    "RunResult",
    "Signal",
    "Step",
    "Study",
    "Summary",
    "WeightedCloud",
    "__version__",
    "classify",
    "create_controller",
    "create_estimator",
    "create_plant",
    "evaluate",
    "load_results",
    "load_study",
    "register_controller",
    "register_estimator",
    "register_plant",
    "run_study",
    "simulate",
]
