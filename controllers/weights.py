"""Moved to :mod:`nmpcbench.plugins.weights` (the framework owns what plugins share); this name
keeps existing imports working."""

from nmpcbench.plugins.weights import (
    constraint_weights,
    error_scale,
    per_component,
    physical_weights,
)

__all__ = ["constraint_weights", "error_scale", "per_component", "physical_weights"]
