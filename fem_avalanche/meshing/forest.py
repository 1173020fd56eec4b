"""An adapted mesh distributed by its base cells: each MPI rank refines the base cells it owns.

Every adapted mesh is the base mesh refined to a size field (adapt.py), and each base cell is the
root of its own refinement (a forest, as p4est's). The base mesh is small and every rank holds it;
its cells are split among the ranks (``owner``: solver/adapted.py, PT-Scotch on the cells' graph
``adjacent`` weighted by the elements each will hold, ``weights``). A rank refines the base cells it
owns together with ``halo`` layers of the base cells around them, so that the red-green-blue closure
reaches its cells as it reaches them in the whole mesh, and keeps its piece: the elements in its own
base cells, those with a vertex it owns, and their nodes.

Numbers that do not depend on the ranks: a node's *home* is the smallest base cell that contains it
(for a dof, the smallest that contains one of its periodic images), a cell's home the base cell it
lies in. The whole mesh's dofs, nodes and cells are numbered home by home, and within one home by
their coordinates (x, then y; for a dof, its image on the low side of a seam; for a cell, its
centroid). A rank numbers the ones whose home it owns from the count per base cell (one sum over the
ranks); the numbers of its ghosts it asks of their owners by their coordinates. An owner that does
not hold a ghost a rank asks for means the two refinements differ there: the piece is made again
with a wider halo (``MAX_HALO`` layers at most), so that a distributed mesh is always the conforming
one the ranks agree on, or an error."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .adapt import Adapter, element_sizes
from .geometry import barycentric
from .meshtri import MeshTri
from .periodic import on_low_side

HALO = 2  # base-cell layers refined around a rank's own: the ghost cells' are then the whole mesh's
MAX_HALO = 4
ON = 1e-9  # a barycentric coordinate below this puts a node on the base cell's edge or vertex


def _min_over(keys: np.ndarray, cells: np.ndarray, size: int) -> np.ndarray:
    out = np.full(size, np.iinfo(np.int64).max, np.int64)
    np.minimum.at(out, keys, cells)
    return out


class Forest:
    """The base mesh's cells as roots: their graph, owners and the homes of their vertices and edges.

    Parameters
    ----------
    adapter : Adapter
        Its base mesh and size field.
    """

    def __init__(self, adapter: Adapter):
        self.adapter = adapter
        base = self.base = adapter.base
        bt = base.mesh.t
        self.ncells = nb = bt.shape[1]
        cells = np.tile(np.arange(nb, dtype=np.int64), 3)
        by_dof = base.dof[bt]
        cv = sp.csr_matrix((np.ones(bt.size), (np.repeat(np.arange(nb), 3), by_dof.T.ravel())), shape=(nb, base.ndof))
        self.adjacent = (cv @ cv.T).tocsr()  # cells sharing a vertex, across the periodic seams too
        # the smallest base cell containing each vertex and each edge, by node and by dof (images as one)
        self.home = {}
        for kind, t, n in (("node", bt, base.mesh.p.shape[1]), ("dof", by_dof, base.ndof)):
            keys = np.concatenate([self._edge_keys(t, i, j, n) for i, j in ((0, 1), (1, 2), (0, 2))])
            edges, inv = np.unique(keys, return_inverse=True)
            self.home[kind] = (n, _min_over(t.ravel(), cells, n),
                               edges, _min_over(inv, cells, len(edges)))

    @staticmethod
    def _edge_keys(t, i, j, n):
        a, b = t[i].astype(np.int64), t[j].astype(np.int64)
        return np.minimum(a, b) * n + np.maximum(a, b)

    # -- owners ---------------------------------------------------------------------------
    def weights(self, zones) -> np.ndarray:
        """The elements each base cell will hold, about: the mean of (base size / size field)^2
        over seven points of the cell (its centroid, the midpoints of its edges and of its
        medians), so that a fine zone's edge through the cell counts in part."""
        bp, bt = self.base.mesh.p, self.base.mesh.t
        a = self.adapter
        v = bp[:, bt]  # (2, 3, cells)
        c = v.mean(1)
        pts = [c] + [0.5 * (v[:, i] + v[:, (i + 1) % 3]) for i in range(3)] + [0.5 * (v[:, i] + c) for i in range(3)]
        s = np.maximum(a.target(np.concatenate(pts, axis=1), zones), a.dx_fine).reshape(len(pts), -1)
        return np.maximum(1.0, ((element_sizes(bp, bt) / s) ** 2).mean(0))

    # -- a rank's piece -----------------------------------------------------------------
    def around(self, mine: np.ndarray, layers: int) -> np.ndarray:
        """The base cells ``mine`` (a mask) with ``layers`` layers of their neighbours."""
        cells = mine.copy()
        for _ in range(layers):
            cells = cells | (self.adjacent @ cells.astype(np.int8) > 0)
        return cells

    def refined(self, cells: np.ndarray, zones) -> tuple[MeshTri, np.ndarray]:
        """The base cells ``cells`` (a mask) refined to the size field, and each element's base cell."""
        bp, bt = self.base.mesh.p, self.base.mesh.t
        ids = np.flatnonzero(cells)
        used, t = np.unique(bt[:, ids], return_inverse=True)
        sub = MeshTri(np.ascontiguousarray(bp[:, used]), np.ascontiguousarray(t.reshape(3, -1)))
        mesh, parent = self.adapter.refined_from(sub, zones, partial=True)
        return mesh, ids[parent]

    def homes(self, mesh: MeshTri, parent: np.ndarray, kind: str) -> np.ndarray:
        """The home (smallest base cell containing it) of each node of ``mesh``, as a node
        (``kind = "node"``) or as a dof (its periodic images' too)."""
        n, vertex, edges, edge_home = self.home[kind]
        bt = self.base.mesh.t if kind == "node" else self.base.dof[self.base.mesh.t]
        first = np.full(mesh.p.shape[1], -1)
        first[mesh.t.ravel()] = np.tile(np.arange(mesh.t.shape[1]), 3)
        b = parent[first]  # a base cell holding each node
        lam = barycentric(self.base.mesh.p, self.base.mesh.t[:, b], mesh.p)
        zero = lam < ON
        out = b.astype(np.int64)
        at = zero.sum(0) == 2  # on a base vertex: the one whose coordinate is 1
        k = np.argmax(lam, axis=0)
        out[at] = vertex[bt[k[at], b[at]]]
        on = zero.sum(0) == 1  # on the base edge opposite the zero coordinate
        z = np.argmax(zero, axis=0)[on]
        i, j = bt[(z + 1) % 3, b[on]].astype(np.int64), bt[(z + 2) % 3, b[on]].astype(np.int64)
        pos = np.searchsorted(edges, np.minimum(i, j) * n + np.maximum(i, j))
        out[on] = edge_home[pos]
        return out


def seam_key(p: np.ndarray, bbox, periodic: str) -> np.ndarray:
    """One complex number per point that its periodic images share: x + i y on the low side."""
    q = on_low_side(p, bbox, periodic)
    return q[0] + 1j * q[1]


def centroid_key(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Each element's centroid as x + i y, summed in an order that does not depend on its vertices'."""
    return np.sort(p[0, t], axis=0).sum(0) / 3.0 + 1j * np.sort(p[1, t], axis=0).sum(0) / 3.0


class Numbering:
    """Natural numbers of one kind (dof, node or cell) of a distributed adapted mesh: the owned ones
    counted home by home, in each home by their keys; ``lookup`` answers the others' questions."""

    def __init__(self, home: np.ndarray, key: np.ndarray, owned: np.ndarray, ncells: int, mpi):
        from mpi4py import MPI
        counts = np.bincount(home[owned], minlength=ncells).astype(np.int64)
        mpi.Allreduce(MPI.IN_PLACE, counts, op=MPI.SUM)
        offset = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.total = int(counts.sum())
        idx = np.flatnonzero(owned)
        order = np.lexsort((key[idx].imag, key[idx].real, home[idx]))
        idx = idx[order]
        h = home[idx]
        start = np.searchsorted(h, h, side="left")  # each home's first place in the sorted list
        self.natural = np.full(len(home), -1, np.int64)
        self.natural[idx] = offset[h] + np.arange(len(idx)) - start
        by_key = np.argsort(key[idx])
        self._keys, self._numbers = key[idx][by_key], self.natural[idx][by_key]

    def lookup(self, keys: np.ndarray) -> np.ndarray:
        """The numbers of the owned items with these keys (-1 for a key this rank does not own)."""
        if not len(self._keys):
            return np.full(len(keys), -1, np.int64)
        pos = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
        return np.where(self._keys[pos] == keys, self._numbers[pos], -1)


def ask_owners(mpi, owner: np.ndarray, keys: np.ndarray, answer) -> np.ndarray:
    """For each key, ``answer(keys)`` on the rank ``owner`` of it (one exchange: each rank sends
    each other rank its questions, answers those it got, and gets its answers back)."""
    size = mpi.Get_size()
    order = np.argsort(owner, kind="stable")
    bounds = np.searchsorted(owner[order], np.arange(size + 1))
    asked = mpi.alltoall([keys[order[bounds[q]:bounds[q + 1]]] for q in range(size)])
    answers = [np.asarray(a) for a in mpi.alltoall([answer(k) for k in asked])]
    out = np.empty((len(keys),) + answers[0].shape[1:], np.int64)  # one number per key, or a row
    for q in range(size):
        out[order[bounds[q]:bounds[q + 1]]] = answers[q]
    return out
