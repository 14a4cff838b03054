"""Construction that is only a check: a study's dry run builds every cell to find what cannot
be built (a bad option, a shape, an unknown name) before any run starts, then drops it.

Within :func:`checking` (this thread or task) a plugin may leave out of its ``build`` what
cannot fail on its configuration and only serves the runs (a choice between equivalent
derivative graphs made by building both, say); the runs build the same cells again, outside
it, and make those choices there. What a check must see is built as always. Within it, too,
evaluation path ``"auto"`` means ``"interpreted"`` (:mod:`nmpcbench.compute.codegen`): a check
does not wait for gcc; the runs compile.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator

_CHECKING: contextvars.ContextVar[bool] = contextvars.ContextVar("checking", default=False)


@contextlib.contextmanager
def checking() -> Iterator[None]:
    """Within this block, :func:`active` is True (module docstring)."""
    token = _CHECKING.set(True)
    try:
        yield
    finally:
        _CHECKING.reset(token)


def active() -> bool:
    """Is this construction only a check (:func:`checking`)?"""
    return _CHECKING.get()
