"""A public call's arguments checked against its annotations before it runs (typeguard).

``@checked`` on a function of the API: an argument of the wrong type is an ``ArgumentError``
naming it (exit 2 on the command line), raised before anything is computed or written, not an
AttributeError or TypeError from deep inside. A path annotated ``str`` may be any ``os.PathLike``.
The ranges of the values are each call's own checks.
"""
from __future__ import annotations

import functools
import inspect
import os
import typing

from typeguard import TypeCheckError, check_type

from .errors import ArgumentError

F = typing.TypeVar("F", bound=typing.Callable[..., typing.Any])


def checked(func: F) -> F:
    """``func`` with its annotated arguments checked first (see the module's docstring)."""
    sig = inspect.signature(func)
    hints: dict | None = None

    @functools.wraps(func)
    def call(*args, **kwargs):
        nonlocal hints
        if hints is None:
            hints = typing.get_type_hints(func)
        try:
            bound = sig.bind(*args, **kwargs)
        except TypeError as exc:  # a missing or unknown argument
            raise ArgumentError("{function}: {why}", function=func.__name__, why=str(exc)) from None
        for name, value in bound.arguments.items():
            kind = sig.parameters[name].kind
            if name not in hints or kind in (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD):
                continue
            if isinstance(value, os.PathLike) and _takes_str(hints[name]):
                bound.arguments[name] = value = os.fspath(value)
            try:
                check_type(value, hints[name])
            except TypeCheckError:
                wanted = func.__annotations__.get(name, hints[name])
                raise ArgumentError("{" + name + "} must be " + _described(wanted) + ", got {v!r}", name,
                                    v=value) from None
        return func(*bound.args, **bound.kwargs)
    return typing.cast(F, call)


def _takes_str(hint) -> bool:
    return hint is str or str in typing.get_args(hint)


def _described(annotation) -> str:
    """``float | None`` -> "a float or None" (as the source spells it)."""
    text = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", str(annotation))
    parts = [p.strip() for p in text.split("|")]
    return " or ".join(p if p == "None" else f"{'an' if p[0] in 'aeiou' else 'a'} {p}" for p in parts)
