"""Periodic sides: the nodes of opposite sides matched geometrically, and the DOF map that identifies them."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError, Named


class MeshError(InputError):
    """A mesh that cannot be used: bad tags, non-matching periodic sides, bad elements."""


class MeshArgumentError(Named, MeshError):
    """A bad argument of a mesh function, named (``errors.Named``): ``from_settings`` gives it as
    the config key (``dx`` -> ``mesh.dx``)."""


def edge_keys(edges: np.ndarray, n: int) -> np.ndarray:
    """One integer per undirected edge (i, j) of a mesh of n nodes: min * n + max."""
    e = np.sort(np.asarray(edges, dtype=np.int64), axis=1)
    return e[:, 0] * n + e[:, 1]


def on_low_side(p: np.ndarray, bbox, periodic: str) -> np.ndarray:
    """The points p (2, n), each on the low side of each periodic seam it lies on (x = x1 taken to
    x0, y = y1 to y0): the same point for all the periodic images of a node."""
    x0, x1, y0, y1 = bbox
    tol = 1e-8 * max(x1 - x0, y1 - y0)
    out = np.array(p, dtype=float, copy=True)
    for k, (lo, hi) in enumerate(((x0, x1), (y0, y1))):
        if "xy"[k] in periodic:
            out[k, np.abs(out[k] - hi) < tol] = lo
    return out


def periodic_dof_map(p, periodic, bbox, tol, source) -> np.ndarray:
    """Identify the nodes of opposite sides (matched geometrically), then number the classes."""
    x0, x1, y0, y1 = bbox
    n = p.shape[1]
    pairs = []
    for axis, lo, hi in (("x", x0, x1), ("y", y0, y1)):
        if axis not in periodic:
            continue
        k = 0 if axis == "x" else 1
        master = np.flatnonzero(np.abs(p[k] - lo) < tol)
        slave = np.flatnonzero(np.abs(p[k] - hi) < tol)
        if len(master) != len(slave):
            raise MeshError(f"{source}: periodic sides in {axis} do not match:"
                            f" {len(master)} nodes at {axis}={lo:g}, {len(slave)} at {axis}={hi:g}")
        other = 1 - k
        tree = cKDTree(p[other, master][:, None])
        dist, j = tree.query(p[other, slave][:, None])
        if len(slave) and (dist.max() > tol or len(np.unique(j)) != len(j)):
            bad = int(np.argmax(dist))
            raise MeshError(f"{source}: periodic sides in {axis} do not match: the node at"
                            f" ({p[0, slave[bad]]:g}, {p[1, slave[bad]]:g}) has no partner on {axis}={lo:g}")
        pairs.append(np.stack([master[j], slave]))
    cls = np.arange(n)
    if pairs:
        both = np.hstack(pairs)
        while True:  # propagate the smallest index through the pairs (corners need two rounds)
            m = np.minimum(cls[both[0]], cls[both[1]])
            new = cls.copy()
            np.minimum.at(new, both[0], m)
            np.minimum.at(new, both[1], m)
            new = new[new]
            if np.array_equal(new, cls):
                break
            cls = new
    return np.unique(cls, return_inverse=True)[1].astype(np.int64)
