"""Expressions over a plant's signal names, parsed into CasADi without evaluating Python.

A study file or a plant module may write a cost or a constraint as text, e.g. ``"-cB * F_V"``.
:func:`parse` reads it with Python's own grammar (:mod:`ast`) and builds the CasADi
expression node by node from a whitelist: numbers, the names of a symbol table, ``+ - * / **``,
unary ``-``/``+``, parentheses and the functions of :data:`FUNCTIONS`. Nothing is ever passed
to ``eval``: an attribute, a subscript, a call of anything else or a name outside the table is
a :class:`~nmpcbench.core.errors.ConfigError` naming it.

The symbol table of a plant (:func:`plant_symbols`): its states, inputs and noise-free outputs
by name, ``du_<input>`` for an input's move ``u(k) - u(k-1)``, ``r_<state>`` for the reference
of a controlled state, and the plant's scalar parameters (``Plant.params``, as constants).
A name that is not a Python identifier (``F/V``) is written with every other character
replaced by ``_`` (``F_V``).
"""

from __future__ import annotations

import ast
import re
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from nmpcbench.core.errors import ConfigError

if TYPE_CHECKING:
    from nmpcbench.core.model import Plant

#: the functions an expression may call
FUNCTIONS: dict[str, Callable[..., Any]] = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "exp": ca.exp, "log": ca.log,
    "sqrt": ca.sqrt, "tanh": ca.tanh, "abs": ca.fabs, "fabs": ca.fabs,
    "max": ca.fmax, "min": ca.fmin, "fmax": ca.fmax, "fmin": ca.fmin,
}
_BINARY = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b,
           ast.Pow: lambda a, b: a ** b}
_MAX_LENGTH = 2000


def identifier(name: str) -> str:
    """``name`` as an expression symbol: every character outside ``[A-Za-z0-9_]`` is ``_``."""
    out = re.sub(r"\W", "_", name, flags=re.ASCII)
    return "_" + out if out[:1].isdigit() else out


def parse(text: str, symbols: Mapping[str, Any], where: str) -> Any:
    """The CasADi expression of ``text`` over ``symbols`` (name -> SX or number).

    Raises ConfigError (one line, naming ``where``) on a syntax error, an unknown name or any
    construct outside the whitelist of the module docstring."""
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"{where}: {text!r} is not an expression; write one as a string, "
                          "e.g. \"-cB * F_V\"")
    if len(text) > _MAX_LENGTH:
        raise ConfigError(f"{where}: the expression is longer than {_MAX_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"{where}: {text!r} is not a valid expression ({exc.msg})") from None
    return _node(tree.body, symbols, where, text)


def _node(node: ast.AST, symbols: Mapping[str, Any], where: str, text: str) -> Any:
    if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not \
            isinstance(node.value, bool):
        return float(node.value)
    if isinstance(node, ast.Name):
        if node.id not in symbols:
            raise ConfigError(f"{where}: unknown symbol {node.id!r} in {text!r}; known: "
                              f"{sorted(symbols)} and functions {sorted(FUNCTIONS)}")
        return symbols[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        return _BINARY[type(node.op)](_node(node.left, symbols, where, text),
                                      _node(node.right, symbols, where, text))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        arg = _node(node.operand, symbols, where, text)
        return -arg if isinstance(node.op, ast.USub) else arg
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in FUNCTIONS and not node.keywords):
        args = [_node(a, symbols, where, text) for a in node.args]
        fn = FUNCTIONS[node.func.id]
        try:
            return fn(*args)
        except (TypeError, NotImplementedError, RuntimeError):
            raise ConfigError(f"{where}: {node.func.id}() takes other arguments than "
                              f"{len(args)} in {text!r}") from None
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        raise ConfigError(f"{where}: unknown function {node.func.id!r} in {text!r}; use one "
                          f"of {sorted(FUNCTIONS)}")
    raise ConfigError(f"{where}: {ast.unparse(node)!r} in {text!r} is not allowed; use "
                      "numbers, signal names, + - * / **, parentheses and "
                      f"{sorted(FUNCTIONS)}")


def plant_symbols(plant: Plant, x: Any, u: Any = None, du: Any = None, r: Any = None,
                  controlled: tuple[int, ...] | None = None) -> dict[str, Any]:
    """The symbol table of the module docstring at the (symbolic) state ``x``, input ``u``,
    input move ``du`` and reference ``r`` (one entry per controlled state, ``controlled``:
    their indices, default the plant's); the parts left None are not in the table (a
    terminal expression has no input)."""
    table: dict[str, Any] = {}

    def add(name: str, value: Any) -> None:
        key = identifier(name)
        if key in table:
            raise ConfigError(f"plant {plant.name}: two signals are both written {key!r} in "
                              "expressions; rename one")
        table[key] = value

    for i, sig in enumerate(plant.states):
        add(sig.name, x[i])
    y = plant.h(x)
    for i, sig in enumerate(plant.outputs):
        add(sig.name, y[i])
    if u is not None:
        for i, sig in enumerate(plant.inputs):
            add(sig.name, u[i])
    if du is not None:
        for i, sig in enumerate(plant.inputs):
            add("du_" + sig.name, du[i])
    if r is not None:
        idx = plant.reference.indices if controlled is None else controlled
        for j, i in enumerate(idx):
            add("r_" + plant.states[i].name, r[j])
    params = {identifier(k): float(v) for k, v in plant.params.items()
              if isinstance(v, int | float | np.number) and not isinstance(v, bool)}
    table = {**params, **table}  # a signal shadows a parameter of the same name
    return table


def input_names(plant: Plant) -> set[str]:
    """The expression symbols that only exist with an input (inputs and their moves)."""
    return ({identifier(s.name) for s in plant.inputs}
            | {identifier("du_" + s.name) for s in plant.inputs})


def names_in(text: str, where: str) -> set[str]:
    """The names an expression uses (its functions excluded); ConfigError on a syntax error."""
    try:
        tree = ast.parse(str(text).strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"{where}: {text!r} is not a valid expression ({exc.msg})") from None
    calls = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call)
             and isinstance(n.func, ast.Name)}
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} - calls
