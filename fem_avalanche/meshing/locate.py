"""Point location in a triangle mesh: the element that contains each point, and its barycentric
weights (for interpolation between meshes and sampling along lines)."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..parallel import workers
from .geometry import barycentric


def locate(mesh, pts: np.ndarray):
    """(elements, barycentric weights (3, n)) of the points (2, n) in ``mesh``; element -1 (weights
    0) for a point outside. A point on a node of the mesh gets one of that node's elements; for
    the others, candidates are the 8 elements with the nearest centroids (a k-d tree,
    as scikit-fem's ``element_finder`` does); a point none of them contains goes to matplotlib's
    trapezoid-map TriFinder, which is exact but slow to build (1.2 s at 70k triangles)."""
    p, t = mesh.p, mesh.t
    n = pts.shape[1]
    elem, w = np.full(n, -1), np.zeros((3, n))
    k = min(8, t.shape[1])
    # Two meshes refined from one base share most of their nodes: a point on a node takes that
    # node's element and weight 1 there, and only the others are searched.
    node = _on_nodes(p, pts)
    e_node = np.full(n, -1)
    e_node[node >= 0] = element_of_node(mesh, node[node >= 0])
    on = np.flatnonzero(e_node >= 0)
    elem[on], w[:, on] = e_node[on], t[:, e_node[on]] == node[on]
    todo = np.flatnonzero(e_node < 0)
    if len(todo):
        _, cand = cKDTree(p[:, t].mean(1).T).query(pts[:, todo].T, k=k, workers=workers())
        cand = cand.reshape(len(todo), k)
        pos = np.arange(len(todo))  # rows of cand still to place
        for j in range(k):
            e = cand[pos, j]
            lam = _barycentric(p, t, e, pts[:, todo])
            inside = lam.min(0) >= -1e-12
            elem[todo[inside]], w[:, todo[inside]] = e[inside], lam[:, inside]
            todo, pos = todo[~inside], pos[~inside]
            if not len(todo):
                break
        if len(todo):
            from matplotlib.tri import Triangulation

            e = np.asarray(Triangulation(p[0], p[1], t.T).get_trifinder()(pts[0, todo], pts[1, todo]))
            found = e >= 0
            elem[todo[found]] = e[found]
            w[:, todo[found]] = _barycentric(p, t, e[found], pts[:, todo[found]])
    return elem, w


def _on_nodes(p: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The node of p each point lies on, or -1. Coordinates are compared on a grid of 2^-30 of
    the extent: a point that round-off puts across a grid line is merely left to the search."""
    lo = np.minimum(p.min(1), pts.min(1, initial=np.inf))
    ext = max(float(np.max(np.maximum(p.max(1), pts.max(1, initial=-np.inf)) - lo)), 1e-300)

    def keys(q):
        i = np.rint((q - lo[:, None]) / ext * 2**30).astype(np.int64)
        return (i[0] << 31) | i[1]

    kp = keys(p)
    order = np.argsort(kp, kind="stable")
    kq = keys(pts)
    j = np.minimum(np.searchsorted(kp[order], kq), len(order) - 1)
    return np.where(kp[order][j] == kq, order[j], -1)


def _barycentric(p, t, e, pts):
    return barycentric(p, t[:, e], pts)


def element_of_node(mesh, nodes: np.ndarray) -> np.ndarray:
    """One element containing each node (-1 for a node of no element)."""
    t = mesh.t
    first = np.full(mesh.p.shape[1], -1)
    first[t[::-1].ravel()] = np.tile(np.arange(t.shape[1]), 3)
    return first[nodes]
