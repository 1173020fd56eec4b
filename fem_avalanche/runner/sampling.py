"""Sampling a P1 field at points and along lines y = const: sparse matrices from a mesh's nodal
values to the samples, on a whole mesh (located, or along node rows by the mesh's edges) or on a
rank's piece of a distributed adapted mesh (``PieceSampler``). The front's analysis reads them."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..meshing.domain import Domain
from ..meshing.locate import locate


def sampling_matrix(mesh, pts: np.ndarray, outside: str = "error"):
    """Sparse matrix taking nodal values of a P1 field on ``mesh`` to its values at the points
    (2, n) (``locate``). A point outside the mesh is an error, or (``outside="zero"``) gets a zero row."""

    elem, w = locate(mesh, pts)
    if np.any(elem < 0) and outside == "error":
        bad = pts[:, np.flatnonzero(elem < 0)[0]]
        raise ValueError(f"sample point ({bad[0]:g}, {bad[1]:g}) is outside the mesh")
    inside = elem >= 0
    rows = np.tile(np.flatnonzero(inside), 3)
    return sp.csr_matrix((w[:, inside].ravel(), (rows, mesh.t[:, elem[inside]].ravel())),
                         shape=(len(inside), mesh.p.shape[1]))


def row_sampling_matrix(mesh, y: np.ndarray, xs: np.ndarray, partial: bool = False):
    """``sampling_matrix`` of the points (xs, y_j), when each line y = y_j is a chain of mesh edges
    across the whole mesh (the node rows of a structured rectangle and of its refinements): a P1
    field is linear along an edge, so sampling is interpolation between the line's consecutive
    nodes, and no point is located. None where some line is not such a chain. ``partial``: a
    piece of a mesh, whose lines are chains of edges where it has them; a point between two line
    nodes that are not an edge of it gets a zero row (with ``covered``, the rows it has)."""
    if partial:
        return _partial_rows(mesh, y, xs)

    p, t = mesh.p, mesh.t
    x0, x1 = p[0].min(), p[0].max()
    tol = 1e-9 * max(x1 - x0, p[1].max() - p[1].min())
    if len(y) < 1 or len(xs) < 1:
        return None
    dy = (y[-1] - y[0]) / (len(y) - 1) if len(y) > 1 else 1.0
    r = (p[1] - y[0]) / dy
    row = np.rint(r).astype(np.int64)
    row[(np.abs(r - row) * dy > tol) | (row < 0) | (row >= len(y))] = -1
    if len(y) > 1 and np.abs(y[0] + dy * np.arange(len(y)) - y).max() > tol:
        return None  # not equally spaced
    on = np.flatnonzero(row >= 0)
    order = on[np.lexsort((p[0, on], row[on]))]  # the nodes on the lines, line by line, in x
    r_on = row[order]
    starts = np.searchsorted(r_on, np.arange(len(y)))
    ends = np.searchsorted(r_on, np.arange(len(y)), side="right") - 1  # each line's last node
    if np.any(ends - starts < 1) or np.abs(p[0, order[starts]] - x0).max() > tol \
            or np.abs(p[0, order[ends]] - x1).max() > tol:
        return None  # a line without nodes across the whole mesh
    # every pair of consecutive nodes on a line must be an edge of the mesh
    n = p.shape[1]
    a, b = t.ravel().astype(np.int64), t[[1, 2, 0]].ravel().astype(np.int64)  # every element's edges
    same = (row[a] >= 0) & (row[a] == row[b])
    edges = np.unique(np.minimum(a[same], b[same]) * n + np.maximum(a[same], b[same]))
    nxt = np.flatnonzero(r_on[1:] == r_on[:-1])
    order = order.astype(np.int64)
    pairs = np.minimum(order[nxt], order[nxt + 1]) * n + np.maximum(order[nxt], order[nxt + 1])
    if not np.isin(pairs, edges).all():
        return None
    # the left node of each sample's edge, within its line
    xn = p[0, order]
    j = np.repeat(np.arange(len(y)), len(xs))
    X = np.tile(np.clip(xs, x0, x1), len(y))
    span = 2.0 * (x1 - x0) + 1.0
    k = np.searchsorted(r_on * span + (xn - x0), j * span + (X - x0), side="right") - 1
    k = np.clip(k, starts[j], ends[j] - 1)
    s = (X - xn[k]) / (xn[k + 1] - xn[k])
    rows = np.arange(len(X))
    return sp.csr_matrix((np.concatenate([1.0 - s, s]), (np.concatenate([rows, rows]),
                          np.concatenate([order[k], order[k + 1]]))), shape=(len(X), n))


def _partial_rows(mesh, y: np.ndarray, xs: np.ndarray):
    """(sampling, covered): ``row_sampling_matrix`` on a piece of a mesh (``partial``)."""
    p, t = mesh.p, mesh.t
    n, m = p.shape[1], len(y) * len(xs)
    tol = 1e-9 * max(float(np.ptp(xs)), float(np.ptp(y)), 1.0)
    dy = (y[-1] - y[0]) / (len(y) - 1) if len(y) > 1 else 1.0
    r = (p[1] - y[0]) / dy
    row = np.rint(r).astype(np.int64)
    row[(np.abs(r - row) * dy > tol) | (row < 0) | (row >= len(y))] = -1
    on = np.flatnonzero(row >= 0)
    if len(on) < 2:
        return sp.csr_matrix((m, n)), np.zeros(m, bool)
    order = on[np.lexsort((p[0, on], row[on]))].astype(np.int64)
    r_on, xn = row[order], p[0, order]
    a, b = t.ravel().astype(np.int64), t[[1, 2, 0]].ravel().astype(np.int64)
    same = (row[a] >= 0) & (row[a] == row[b])
    edges = np.unique(np.minimum(a[same], b[same]) * n + np.maximum(a[same], b[same]))
    j = np.repeat(np.arange(len(y)), len(xs))
    X = np.tile(xs, len(y))
    span = 2.0 * (float(np.ptp(xs)) + float(np.ptp(p[0]))) + 1.0
    key, at = r_on * span + (xn - xs[0]), j * span + (X - xs[0])
    def pair(k):  # the line nodes k, k + 1 about each point, and whether they are an edge of the piece
        k = np.clip(k, 0, len(order) - 2)
        lo, hi = order[k], order[k + 1]
        return k, lo, hi, (r_on[k] == j) & (r_on[k + 1] == j) & (xn[k] <= X + tol) & (X - tol <= xn[k + 1]) & \
            np.isin(np.minimum(lo, hi) * n + np.maximum(lo, hi), edges)
    # the edge that begins at or before the point, else (a point on a line's last node) the one ending there
    k, lo, hi, covered = pair(np.searchsorted(key, at + tol, side="right") - 1)
    k2, lo2, hi2, covered2 = pair(np.searchsorted(key, at - tol, side="left") - 1)
    use = ~covered & covered2
    k, lo, hi, covered = np.where(use, k2, k), np.where(use, lo2, lo), np.where(use, hi2, hi), covered | covered2
    s_ = np.clip((X - xn[k]) / np.where(covered, xn[k + 1] - xn[k], 1.0), 0.0, 1.0)
    rows = np.flatnonzero(covered)
    return sp.csr_matrix((np.concatenate([1.0 - s_[rows], s_[rows]]), (np.concatenate([rows, rows]),
                          np.concatenate([lo[rows], hi[rows]]))), shape=(m, n)), covered


class PieceSampler:
    """The front's sampling lines on a distributed adapted mesh: each point is sampled by the rank
    that owns its base cell (found once on the base mesh, which every mesh refines), on its piece;
    the products with the sampling sum the ranks' rows (``distributed.Rows``)."""

    def __init__(self, base: Domain):
        self.base = base
        self._key: tuple | None = None
        self._cells = np.zeros(0, np.int64)

    def __call__(self, domain, xs: np.ndarray, y: np.ndarray):
        from ..solver.distributed import Rows
        x0, x1, _, _ = domain.bbox
        X, Y = np.meshgrid(xs, y)
        pts = np.array([np.clip(X.ravel(), x0 + 1e-12 * (x1 - x0), x1 - 1e-12 * (x1 - x0)), Y.ravel()])
        if self._key != (len(xs), len(y)):
            self._cells, self._key = locate(self.base.mesh, pts)[0], (len(xs), len(y))
        part = domain.part
        rows = np.flatnonzero(np.isin(self._cells, domain.cell_home[part.cells]))
        # along node rows of the mesh by its edges (an adapted rectangle's), else located
        by_rows, covered = row_sampling_matrix(domain.mesh, y, xs, partial=True)
        if covered[rows].all():
            local = sp.csr_matrix(by_rows[rows])
        else:
            local = sampling_matrix(domain.mesh, pts[:, rows], outside="zero")
        inside = np.zeros(pts.shape[1])
        inside[rows] = np.asarray(abs(local).sum(1)).ravel()
        return Rows(part, rows, local, (pts.shape[1], domain.nodes)), part.add(inside) > 0
