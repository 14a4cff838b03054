"""Evaluate CasADi Functions on preallocated numpy buffers.

A plain Python call of a small CasADi Function costs ~50 us, almost all of it converting numpy
arrays to and from DM; the Function itself runs in ~0.1-1 us. :class:`BufferedFunction` binds
one flat numpy array per input and output once (``Function.buffer``), so a call is a few
``np.copyto`` plus the evaluation. Used by the estimators' and the NMPC's per-step calls.

Arrays are column-major (CasADi's order); matrices are exposed as Fortran-ordered views.
Outputs are views of the internal buffers: they are overwritten by the next call, so copy
what you keep.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _dense(f: ca.Function) -> ca.Function:
    """``f`` with dense inputs and outputs (buffers hold every entry)."""
    if all(f.sparsity_in(i).is_dense() for i in range(f.n_in())) and all(
            f.sparsity_out(i).is_dense() for i in range(f.n_out())):
        return f
    args = [ca.MX.sym(f.name_in(i), *f.size_in(i)) for i in range(f.n_in())]
    outs = f.call(args)
    return ca.Function(f.name() + "_dense", args, [ca.densify(o) for o in outs],
                       f.name_in(), f.name_out())


class BufferedFunction:
    """A CasADi Function evaluated in place: ``outs = bf(*inputs)``."""

    def __init__(self, f: ca.Function) -> None:
        f = _dense(f)
        self.f = f
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._buf, self._eval = f.buffer()
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._out):
            self._buf.set_res(i, memoryview(a))
        shape = [f.size_out(i) for i in range(f.n_out())]
        self.outputs = [a.reshape(s, order="F") if s[1] > 1 else a
                        for a, s in zip(self._out, shape, strict=True)]
        self._in_shape = [f.size_in(i) for i in range(f.n_in())]

    def stats(self) -> dict:
        """The Function's statistics of the last buffered call (solvers: status, iterations)."""
        return self._buf.stats()

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for buf, a, shape in zip(self._in, args, self._in_shape, strict=True):
            a = np.asarray(a, dtype=float)
            if shape[1] > 1 and a.ndim == 2:
                buf[:] = a.ravel(order="F")
            else:
                buf[:] = a.ravel()
        self._eval()
        return self.outputs
