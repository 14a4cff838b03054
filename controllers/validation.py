"""Moved to :mod:`nmpcbench.plugins.validation` (the framework owns what plugins share); this
name keeps existing imports working."""

from nmpcbench.plugins.validation import (
    check,
    finite,
    in_range,
    integer,
    nonnegative,
    one_of,
    positive,
)

__all__ = ["check", "finite", "in_range", "integer", "nonnegative", "one_of", "positive"]
