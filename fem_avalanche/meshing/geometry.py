"""Triangle geometry, written once: for triangles (a, b, c) the columns of the element map's
Jacobian, J = [b - a, c - a], and det J = 2 |T| (positive for counter-clockwise vertices).

``p``: (2, n) node coordinates; ``t``: (3, ne) vertex indices. Every caller computes det J by
the same floating-point operations, so that an area, a size or a gradient of one element is the
same number wherever it is taken.
"""
from __future__ import annotations

import numpy as np


def jacobian(p: np.ndarray, t: np.ndarray):
    """(a, b - a, c - a, det J): the first vertex, the two edge vectors from it, and det J."""
    a, b, c = p[:, t[0]], p[:, t[1]], p[:, t[2]]
    u, v = b - a, c - a
    return a, u, v, u[0] * v[1] - v[0] * u[1]


def areas(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """|T| of each element."""
    return 0.5 * np.abs(jacobian(p, t)[3])


def gradients(p: np.ndarray, t: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d f/dx, d f/dy) of the P1 field f (nodal values) on each element."""
    _, u, v, det = jacobian(p, t)
    df_b, df_c = f[t[1]] - f[t[0]], f[t[2]] - f[t[0]]
    return (df_b * v[1] - df_c * u[1]) / det, (df_c * u[0] - df_b * v[0]) / det


def barycentric(p: np.ndarray, t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(3, m): the barycentric coordinates of point pts[:, i] in element t[:, i]."""
    a, u, v, det = jacobian(p, t)
    l1 = ((pts[0] - a[0]) * v[1] - v[0] * (pts[1] - a[1])) / det
    l2 = (u[0] * (pts[1] - a[1]) - (pts[0] - a[0]) * u[1]) / det
    return np.array([1.0 - l1 - l2, l1, l2])
