"""scikit-fem's ``MeshTri`` with its facets (edges) found from integer keys.

``Mesh.build_entities`` finds the unique facets with ``np.unique(..., axis=1)``, which sorts the
columns as structured records: at 120 000 elements that is about 150 ms, and every
``refined(marked)`` of an adaptation needs it (the red-green-blue refinement walks the facets).
The key min * n + max of each edge sorts in the same order (lexicographic in the sorted vertex
pair), so ``np.unique`` on the keys gives the same ``facets`` and ``t2f``, about 10x faster.

``refined_tracked`` is ``refined(marked)`` that also says which element each new one lies in;
given a periodic mesh's seam pairs, the closure of the red-green-blue refinement also passes
between the two images of each seam facet, as between the two elements of an interior facet, so
that a seam is refined like any other line of the mesh.

``renumbered`` orders the nodes of a mesh by reverse Cuthill-McKee and its elements by their
smallest vertex. Refinement appends every new node, so an adapted mesh's elements span its
whole node range; in the new order an element's vertices and its neighbours' lie close in
memory, where the assembly's sums onto the matrix pattern and the sparse products read and write.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import skfem
from scipy.sparse.csgraph import reverse_cuthill_mckee


class MeshTri(skfem.MeshTri):
    """``skfem.MeshTri``, the same in every respect but the speed of ``facets`` and ``t2f``."""

    def _init_facets(self):
        t, n = self.t, self.p.shape[1]
        edges = np.hstack([t[list(ix)] for ix in self.elem.refdom.facets])
        lo, hi = edges.min(0).astype(np.int64), edges.max(0).astype(np.int64)
        keys, inverse = np.unique(lo * n + hi, return_inverse=True)
        self._facets = np.ascontiguousarray(np.array([keys // n, keys % n], dtype=t.dtype))
        self._t2f = inverse.reshape(len(self.elem.refdom.facets), t.shape[1])

    def refined_tracked(self, marked: np.ndarray, pairs: np.ndarray | None = None) -> tuple["MeshTri", np.ndarray]:
        """``refined(marked)``, and the element of this mesh that each new element lies in. With
        ``pairs``, facet pairs[0, i] and pairs[1, i] are one facet (a periodic seam's two images):
        skfem's closure (split an element's longest edge when any of its edges is split), with a
        split image splitting its partner."""
        m = dataclasses.replace(self, t=self._adaptive_sort_mesh(self.p, self.t), sort_t=False)
        if pairs is None:
            facets = self._adaptive_find_facets(m, marked)
        else:
            if not np.array_equal(m.facets, self.facets):  # the pairs are numbered on self
                raise ValueError("sorting the elements renumbered the facets")
            facets = np.zeros(m.facets.shape[1], dtype=np.int32)
            facets[m.t2f[:, marked].flatten("F")] = 1
            a, b = pairs
            prev = -1
            while np.count_nonzero(facets) > prev:
                prev = int(np.count_nonzero(facets))
                t2facets = facets[m.t2f]
                t2facets[2, t2facets[0] + t2facets[1] > 0] = 1  # row 2: the longest edge, after sorting
                facets[m.t2f[t2facets == 1]] = 1
                facets[a] = facets[b] = facets[a] | facets[b]
        doflocs, t, subdomains = self._adaptive_split_elements(m, facets, self._subdomains)
        return (dataclasses.replace(self, doflocs=doflocs, t=t, _boundaries=None, _subdomains=subdomains),
                children(m, facets))


def children(m, facets: np.ndarray) -> np.ndarray:
    """The element of ``m`` (the longest-edge-sorted mesh that skfem's ``_adaptive_split_elements``
    splits) that each new element comes from, in the order that function makes them: the elements
    left whole, then the red, blue and green ones' children, group by group."""
    ix = np.full(m.facets.shape[1], -1, dtype=np.int64)
    ix[facets == 1] = 0
    ix = ix[m.t2f]
    split = ix >= 0
    red = split.all(0)
    blue1 = ~split[0] & split[1] & split[2]
    blue2 = split[0] & ~split[1] & split[2]
    green = ~split[0] & ~split[1] & split[2]
    rest = ~split.any(0)
    return np.concatenate([np.flatnonzero(rest), np.tile(np.flatnonzero(red), 4), np.tile(np.flatnonzero(blue1), 3),
                           np.tile(np.flatnonzero(blue2), 3), np.tile(np.flatnonzero(green), 2)])


def renumbered(mesh: MeshTri) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p, t, order) of the same mesh with its nodes in reverse Cuthill-McKee order of the node
    graph (``order``: new node -> old node) and its elements by their smallest vertex (a stable
    sort). Each element keeps its vertices (sorted, as ``MeshTri`` keeps them), so it is the same
    triangulation; the order depends only on the mesh (the same on every rank)."""
    n = mesh.p.shape[1]
    i, j = mesh.facets
    graph = sp.csr_matrix((np.ones(2 * i.size, np.int8), (np.r_[i, j], np.r_[j, i])), shape=(n, n))
    order = reverse_cuthill_mckee(graph, symmetric_mode=True)  # new -> old
    new = np.empty(n, dtype=mesh.t.dtype)
    new[order] = np.arange(n, dtype=mesh.t.dtype)
    t = np.sort(new[mesh.t], axis=0)
    t = np.ascontiguousarray(t[:, np.argsort(t[0], kind="stable")])
    return np.ascontiguousarray(mesh.p[:, order]), t, order
