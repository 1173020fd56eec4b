"""Spatially varying inclination: phi(x, y) and delta0(x, y) given as expressions.

A chute that flattens into a runout zone has a smaller phi = tan(angle) and a smaller delta0
there. ``[fields]`` in a config gives either as a numpy expression of x and y, e.g.

    delta0 = "1.16 - 0.5 / (1 + exp(-(x - 150) / 5))"

Only arithmetic, comparisons, x, y, pi, e and the functions in FUNCTIONS are allowed (the
expression is parsed, never executed as arbitrary code). phi enters the transport at element
centroids (mean of its nodal values), delta0 the reaction at the nodes, as the constants do.
"""
from __future__ import annotations

import ast
import math

import numpy as np

from .errors import InputError

FUNCTIONS = {name: getattr(np, name) for name in (
    "exp", "log", "sqrt", "sin", "cos", "tan", "tanh", "arctan", "abs", "minimum", "maximum", "where", "clip")}
CONSTANTS = {"pi": math.pi, "e": math.e}
FIELD_NAMES = ("phi", "delta0")
_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Compare, ast.Call, ast.Name, ast.Load, ast.Constant,
          ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd, ast.Mod,
          ast.Lt, ast.LtE, ast.Gt, ast.GtE, ast.BoolOp, ast.And, ast.Or)


class FieldError(InputError):
    pass


def compile_expression(text: str, key: str):
    """Parse ``text`` into f(x, y) -> array; a FieldError names ``key`` and the bad part."""
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise FieldError(f"{key}: cannot parse {text!r}: {exc.msg}") from None
    for node in ast.walk(tree):
        if not isinstance(node, _NODES):
            raise FieldError(f"{key}: {type(node).__name__} is not allowed in {text!r}")
        if isinstance(node, ast.Name) and node.id not in ("x", "y", *FUNCTIONS, *CONSTANTS):
            raise FieldError(f"{key}: unknown name {node.id!r} in {text!r}"
                             f" (allowed: x, y, {', '.join([*CONSTANTS, *FUNCTIONS])})")
        if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS):
            raise FieldError(f"{key}: only the functions {', '.join(FUNCTIONS)} may be called in {text!r}")
        if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float)):
            raise FieldError(f"{key}: constant {node.value!r} is not a number in {text!r}")
    code = compile(tree, f"<{key}>", "eval")

    def f(x, y):
        with np.errstate(all="ignore"):
            v = eval(code, {"__builtins__": {}}, dict(FUNCTIONS, **CONSTANTS, x=x, y=y))
        return np.broadcast_to(np.asarray(v, dtype=float), np.shape(x)).copy()
    return f


def evaluate(fields: dict, coords: np.ndarray) -> dict:
    """Nodal values {name: array} of the non-empty expressions at coords (2, n), checked:
    finite everywhere, and phi > 0."""
    out = {}
    for name, text in fields.items():
        if name not in FIELD_NAMES:
            raise FieldError(f"fields.{name}: unknown field (expected one of {FIELD_NAMES})")
        if not text:
            continue
        v = compile_expression(text, f"fields.{name}")(coords[0], coords[1])
        bad = ~np.isfinite(v) | ((v <= 0) if name == "phi" else False)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            need = "finite and > 0" if name == "phi" else "finite"
            raise FieldError(f"fields.{name} = {text!r} must be {need} everywhere on the mesh;"
                             f" it is {v[k]:g} at ({coords[0, k]:g}, {coords[1, k]:g})")
        out[name] = v
    return out
