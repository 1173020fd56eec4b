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

from ..errors import InputError

FUNCTIONS = {name: getattr(np, name) for name in (
    "exp", "log", "sqrt", "sin", "cos", "tan", "tanh", "arctan", "abs", "minimum", "maximum", "where", "clip")}
CONSTANTS = {"pi": math.pi, "e": math.e}
FIELD_NAMES = ("phi", "delta0")
_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Compare, ast.Call, ast.Name, ast.Load, ast.Constant,
          ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.USub, ast.UAdd, ast.Mod,
          ast.Lt, ast.LtE, ast.Gt, ast.GtE)
MAX_LENGTH, MAX_NODES, MAX_DEPTH = 2000, 400, 40  # bounds on an expression's text and tree


class FieldError(InputError):
    pass


def _depth(tree) -> int:
    deepest, stack = 0, [(tree, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        stack.extend((child, d + 1) for child in ast.iter_child_nodes(node))
    return deepest


def compile_expression(text: str, key: str):
    """Parse ``text`` into f(x, y) -> array; a FieldError names ``key`` and the bad part.

    Numbers become numpy floats, so overflow gives inf and 1/0 gives inf (refused later where
    the field must be finite), never an exception or an unbounded integer power."""
    if len(text) > MAX_LENGTH:
        raise FieldError(f"{key}: expression of {len(text)} characters; at most {MAX_LENGTH}")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise FieldError(f"{key}: cannot parse {text!r}: {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise FieldError(f"{key}: expression too deeply nested: {text[:60]!r}...") from None
    nodes = list(ast.walk(tree))
    if len(nodes) > MAX_NODES or _depth(tree) > MAX_DEPTH:
        raise FieldError(f"{key}: expression too large ({len(nodes)} parts, nesting {_depth(tree)};"
                         f" at most {MAX_NODES} and {MAX_DEPTH})")
    constants: dict[str, np.float64] = {}
    for node in nodes:
        if isinstance(node, (ast.BoolOp, ast.And, ast.Or)):
            raise FieldError(f"{key}: 'and'/'or' are not allowed in {text!r}; use where(condition, a, b)")
        if not isinstance(node, _NODES):
            raise FieldError(f"{key}: {type(node).__name__} is not allowed in {text!r}")
        if isinstance(node, ast.Name) and node.id not in ("x", "y", *FUNCTIONS, *CONSTANTS):
            raise FieldError(f"{key}: unknown name {node.id!r} in {text!r}"
                             f" (allowed: x, y, {', '.join([*CONSTANTS, *FUNCTIONS])})")
        if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS):
            raise FieldError(f"{key}: only the functions {', '.join(FUNCTIONS)} may be called in {text!r}")
        if isinstance(node, ast.Constant):
            if not isinstance(node.value, (int, float)) or isinstance(node.value, bool):
                raise FieldError(f"{key}: constant {node.value!r} is not a number in {text!r}")
            name = f"_c{len(constants)}"
            constants[name] = np.float64(float(node.value)) if abs(node.value) < 1e308 else np.float64(np.inf)
            node.__class__ = ast.Name  # type: ignore[assignment]  # the constant becomes a name bound to a numpy float
            node.id, node.ctx = name, ast.Load()  # type: ignore[attr-defined]
    code = compile(tree, f"<{key}>", "eval")
    namespace = dict(FUNCTIONS, **CONSTANTS, **constants)

    def f(x, y):
        try:
            with np.errstate(all="ignore"):
                v = eval(code, {"__builtins__": {}}, dict(namespace, x=x, y=y))
            return np.broadcast_to(np.asarray(v, dtype=float), np.shape(x)).copy()
        except Exception as exc:  # wrong arguments, shapes or types: name the key, not numpy
            raise FieldError(f"{key}: cannot evaluate {text!r}: {exc}") from None

    probe = np.array([0.0, 0.5, 1.0])
    f(probe, probe)  # wrong arguments are found now, not on the mesh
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
