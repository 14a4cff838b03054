"""The estimator part of a controller, composed by every controller that takes one by name.

A controller's ``Config`` names its estimator (``estimator = "ekf" | "ukf" | "pf" | "true" |
"auto"``, or any registered one) and its parameters (``estimator_params``); the controller
holds an :class:`Estimating` built from them and forwards ``build``, ``reset`` and ``update``.
``"auto"`` is the true state where the plant measures the full state without noise
(``plant.full_state``) and the controller's preferred filter otherwise (an EKF, or the particle
filter for PF-MPC); it is resolved at build, per plant.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nmpcbench.core.interfaces import Estimator, Problem, check_built
from nmpcbench.plugins.registry import create_estimator


class Estimating:
    """Which estimator, its parameters, and its life cycle.

    Args:
        who: the controller's name, for messages.
        name: estimator name or ``"auto"``.
        params: the estimator's parameters (validated here when ``name`` is explicit, at build
            for ``"auto"``).
        auto: what ``"auto"`` means where the plant does not measure the full state.
    """

    def __init__(self, who: str, name: str, params: dict[str, Any] | None,
                 auto: str = "ekf") -> None:
        self.who, self.name, self.params, self.auto = who, name, dict(params or {}), auto
        self.estimator: Estimator | None = (
            None if name == "auto" else create_estimator(name, self.params))
        self.used: str | None = None if name == "auto" else name

    def build(self, problem: Problem) -> None:
        """Resolve ``"auto"`` for ``problem.plant`` and build the estimator."""
        if self.name == "auto":
            self.used = "true" if problem.plant.full_state else self.auto
            self.estimator = create_estimator(self.used, self.params)
        self.built.build(problem)
        check_built(self.built, Estimator, f"{self.who}'s estimator {self.used!r}")

    def reset(self, rng: np.random.Generator) -> None:
        """Start the estimator's episode (its initial estimate; draws from ``rng``)."""
        self.built.reset(rng)

    def update(self, k: int, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """x_hat(k|k) from y(k) and u(k-1)."""
        return self.built.update(k, y, u_prev)

    @property
    def built(self) -> Estimator:
        if self.estimator is None:
            raise RuntimeError(f"{self.who}: call build(problem) before reset or step")
        return self.estimator

    @property
    def needs_true_state(self) -> bool:
        """Whether the estimator takes the true state instead of the measurement."""
        return bool(self.estimator is not None and self.estimator.needs_true_state)

    def describe(self) -> dict[str, Any]:
        """The estimator actually used (``"auto"`` resolved), for run records."""
        return {"estimator_used": self.used}
