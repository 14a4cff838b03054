"""CasADi Functions bound to preallocated numpy arrays: a call without argument conversion.

Calling a CasADi Function from Python costs tens of microseconds, almost all of it converting
the arguments and results. ``Function.buffer()`` instead lets the Function read its inputs from,
and write its outputs to, fixed memory; a call is then one C++ dispatch. The numbers are those
of an ordinary call of the same Function, bit for bit (the same virtual machine evaluates it).

Memory layout: CasADi stores matrices column-major, numpy C-order arrays row-major, so a CasADi
``(rows, cols)`` input is a numpy ``(cols, rows)`` array -- batch first, one sample per row.

:class:`nmpcbench.compute.codegen.Buffered` adds gcc compilation on top of this binding.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def densified(fn: ca.Function) -> ca.Function:
    """``fn`` with dense inputs and outputs (so buffers can hold every entry)."""
    if all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in())) and all(
            fn.sparsity_out(i).is_dense() for i in range(fn.n_out())):
        return fn
    args = [ca.MX.sym(fn.name_in(i), *fn.size_in(i)) for i in range(fn.n_in())]
    outs = fn.call(args)
    return ca.Function(fn.name() + "_dense", args, [ca.densify(o) for o in outs],
                       fn.name_in(), fn.name_out())


class BufferedFunction:
    """A Function bound to preallocated numpy arrays: ``b()`` evaluates in place.

    ``b.inputs[i]`` / ``b.outputs[i]`` are C-order arrays of shape ``(cols, rows)`` of the
    Function's i-th input/output (see the module docstring for the layout). Write inputs in
    place (``b.inputs[0][...] = x`` or ``np.copyto``), never rebind them: the Function holds
    their addresses. The Function must have dense inputs and outputs (:func:`densified`).

    ``b.call(*args)`` is the convenience form: it copies ``args`` (CasADi shapes ``(rows,
    cols)`` or vectors) into the inputs, evaluates, and returns the outputs as views in CasADi
    shapes (vectors flat); they are overwritten by the next call, so copy what you keep.

    ``inputs`` / ``outputs`` (optional, per argument, None for a fresh zero array) bind given
    arrays instead: C-contiguous float64 of the shape above, for example another Function's
    buffers, so that one Function writes where the next reads and no copy is needed between
    them. An input and an output of the same call must not share memory.
    """

    def __init__(self, fn: ca.Function,
                 inputs: list[np.ndarray | None] | None = None,
                 outputs: list[np.ndarray | None] | None = None) -> None:
        self.fn = fn
        self.inputs = [_array(fn.name_in(i), (fn.size2_in(i), fn.size1_in(i)),
                              None if inputs is None else inputs[i]) for i in range(fn.n_in())]
        self.outputs = [_array(fn.name_out(i), (fn.size2_out(i), fn.size1_out(i)),
                               None if outputs is None else outputs[i])
                        for i in range(fn.n_out())]
        self._buf, self._eval = fn.buffer()
        # (casadi's stubs ask for a size argument the Python binding does not take)
        for i, arr in enumerate(self.inputs):
            self._buf.set_arg(i, memoryview(arr))  # type: ignore[call-arg, arg-type]
        for i, arr in enumerate(self.outputs):
            self._buf.set_res(i, memoryview(arr))  # type: ignore[call-arg, arg-type]
        # the same memory in CasADi's (rows, cols) shape: a transposed view; vectors flat
        self._in_views = [a.T if a.shape[0] > 1 else a.reshape(-1) for a in self.inputs]
        self._out_views = [a.T if a.shape[0] > 1 else a.reshape(-1) for a in self.outputs]

    def __call__(self) -> None:
        self._eval()

    def bound_to(self, inputs: list[np.ndarray | None] | None = None,
                 outputs: list[np.ndarray | None] | None = None) -> BufferedFunction:
        """The same Function (compiled or not) bound to other arrays (see the class
        docstring; None: fresh zeros)."""
        return BufferedFunction(self.fn, inputs, outputs)

    def call(self, *args: np.ndarray) -> list[np.ndarray]:
        for view, a in zip(self._in_views, args, strict=True):
            view[...] = np.reshape(a, view.shape)
        self._eval()
        return self._out_views

    def stats(self) -> dict:
        """The Function's statistics after the last call (solvers: status, iterations)."""
        return self._buf.stats()


def _array(name: str, shape: tuple[int, int], given: np.ndarray | None) -> np.ndarray:
    """``given`` checked for binding (dtype, layout, shape), or zeros of ``shape``."""
    if given is None:
        return np.zeros(shape)
    if (given.dtype != np.float64 or not given.flags.c_contiguous or given.shape != shape
            or not given.flags.writeable):
        raise ValueError(f"buffer {name!r}: need a writeable C-contiguous float64 array of "
                         f"shape {shape}, got {given.dtype} {given.shape}")
    return given
