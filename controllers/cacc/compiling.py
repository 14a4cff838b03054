"""Compiler flags for CACC's per-step Functions (:data:`FLAGS`), and :func:`compiled`.

``-O3`` and ``-fno-semantic-interposition``. The generated C calls its own helpers
(``casadi_copy``, ``casadi_sq``, ``casadi_mtimes_dense``, ...) as global functions; in a
``-fPIC`` library gcc must then assume they can be replaced at load time and calls each through
the PLT instead of inlining it. With the flag it inlines them, and ``-O3`` unrolls the short
element loops of the fused graph. Neither flag permits reassociation, contraction into fused
multiply-adds or any other change of the floating-point operations, so results are those of
the default flags bit for bit (``-ffp-contract=off``: nor FMA contraction on targets that have
it, as in the defaults). The first build on a machine is at ``-Og``
(:mod:`nmpcbench.compute.libcache`). ``NMPCBENCH_CFLAGS``, where set, replaces these flags as it
replaces the defaults (:func:`nmpcbench.compute.codegen.compile_function`).
"""

from __future__ import annotations

import casadi as ca

from nmpcbench.compute.codegen import Buffered

#: compiler flags of CACC's Functions (``-fPIC -shared`` make the library)
FLAGS = ("-O3", "-fno-semantic-interposition", "-ffp-contract=off", "-fPIC", "-shared")


def compiled(fn: ca.Function, path: str = "auto") -> Buffered:
    """``fn`` compiled with :data:`FLAGS` where possible (``path`` as in
    :class:`~nmpcbench.compute.codegen.Buffered`), bound to preallocated numpy arrays."""
    return Buffered(fn, path, FLAGS)
