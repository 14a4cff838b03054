"""Moved to :mod:`nmpcbench.plugins.estimating` (the framework owns what plugins share); this
name keeps existing imports working."""

from nmpcbench.plugins.estimating import Estimating

__all__ = ["Estimating"]
