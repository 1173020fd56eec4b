"""Ranges and lists of numbers given as text (the command line, sweep files): ``a:b:n``, ``v1,v2,...``."""
from __future__ import annotations

import math

import numpy as np

from ..errors import ArgumentError


def parse_range(text: str, name: str, largest: int = 100_000) -> np.ndarray:
    """``a:b:n`` -> n values from a to b, finite with a < b and 2 <= n <= largest; ``name``: the argument's."""
    try:
        sa, sb, sn = str(text).split(":")
        a, b, n = float(sa), float(sb), int(sn)
    except ValueError:
        raise ArgumentError("{" + name + "}: a range must be a:b:n (e.g. 2.1:2.4:7), got {given!r}", name,
                            given=text) from None
    if n < 2 or not a < b or not (math.isfinite(a) and math.isfinite(b)):
        raise ArgumentError("{" + name + "}: a range a:b:n needs finite a < b and n >= 2, got {given!r}", name,
                            given=text)
    if n > largest:
        raise ArgumentError("{" + name + "} asks for {n} values; at most {k}", name, n=n, k=largest)
    return np.linspace(a, b, n)


def parse_levels(text: str, kind, largest: int, name: str = "levels") -> list:
    """``v1,v2,...``: at least two increasing positive values of ``kind``, the last <= largest."""
    try:
        vals = [kind(v) for v in text.split(",")]
    except ValueError:
        raise ArgumentError("{" + name + "} must be comma-separated {kind}s, got {given!r}", name, kind=kind.__name__,
                            given=text) from None
    if len(vals) < 2 or any(v <= 0 for v in vals) or any(b <= a for a, b in zip(vals, vals[1:])):
        raise ArgumentError("{" + name + "} needs at least two increasing positive values, got {given!r}", name,
                            given=text)
    if vals[-1] > largest:
        raise ArgumentError("{" + name + "}: {v} is too large for this study; at most {largest}", name, v=vals[-1],
                            largest=largest)
    return vals
