"""The transfer of states between adapted meshes (adapt.py).

``Transfer``: P1 interpolation at the new nodes, written v_a + l_b (v_b - v_a) + l_c (v_c - v_a)
so that a constant is copied bit for bit, and a node that coincides with an old one copies its
value. Interpolation keeps A >= 0 (a convex combination). Where the meshes are not nested it
changes the integral of h; the defect D is added back at the interpolated dofs, in proportion to
the variation of h about them (m_i the lumped masses):

    h_i += D w_i / sum_j m_j w_j,   w_i = max - min of old h about dof i,

so the mass sum_i m_i h_i is kept to round-off and a flat (static) deposit is not touched. "About
dof i": over the old element's vertices (of an old edge's two, for a point on one), or, where dof
i is an old node, over all the old elements at it (its periodic images' too): so that w does not
depend on which of two elements the point was located in.
``transfer_errors`` measures what a transfer changed, at the old dofs.

Between two pieces of a distributed adapted mesh with the same base cells (solver/adapted.py),
each rank maps its owned dofs, which lie in its own base cells and so in its old piece; the sums
run over the ranks (the ``part``'s reductions) and the ghosts are then taken from their owners.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from .adapt import AdaptError, element_sizes
from .domain import Domain
from .locate import element_of_node, locate


class Transfer:
    """The map of states from the dofs of ``old`` to those of ``new`` (module docstring): the points
    are located once, then ``T(u, old_mass, new_mass, held)`` maps each state of the history.

    Parameters
    ----------
    old, new : Domain
        The meshes a state moves between.
    """

    def __init__(self, old: Domain, new: Domain):
        self.old, self.new = old, new
        self.part = part = getattr(new, "part", None)
        self.k = new.ndof if part is None else part.owned  # the dofs mapped here
        old_part: Any = getattr(old, "part", None)
        self.old_owned = old.ndof if old_part is None else old_part.owned
        pts = new.dof_coords if part is None else _owned_points(old, new, self.k)
        elem, w = locate(old.mesh, pts)
        lost = elem < 0
        if lost.any():  # a node on the boundary that round-off put outside: its nearest old node
            _, near = cKDTree(old.mesh.p.T).query(pts[:, lost].T)
            elem[lost] = element_of_node(old.mesh, near)
            w[:, lost] = (old.mesh.t[:, elem[lost]] == near).astype(float)
        self.w, self.corners = w, old.dof[old.mesh.t[:, elem]]  # (3, n_new) weights and old dofs
        self.copy = w.max(0) > 1.0 - 1e-10
        self.pick_node = old.mesh.t[w.argmax(0), elem]
        self.pick = old.dof[self.pick_node]

    def __call__(self, u: np.ndarray, old_mass: np.ndarray, new_mass: np.ndarray,
                 held: np.ndarray | None = None) -> np.ndarray:
        """u = (h, A) on the new dofs, the mass of h kept; ``held``: new dofs not to correct (inflow)."""
        old, w, copy, part = self.old, self.w, self.copy, self.part
        n_old, n_new = old.ndof, self.k
        out = np.empty(2 * n_new)
        for off_old, off_new in ((0, 0), (n_old, n_new)):
            v = u[off_old:off_old + n_old][self.corners]
            val = v[0] + w[1] * (v[1] - v[0]) + w[2] * (v[2] - v[0])
            val[copy] = u[off_old + self.pick[copy]]
            out[off_new:off_new + n_new] = val
        if not (np.all(np.isfinite(out)) if part is None else part.all(bool(np.all(np.isfinite(out))))):
            raise AdaptError("the transfer to the adapted mesh produced non-finite values")
        # the variation of old h over the element of each point (about an old node: all its elements)
        v = u[:n_old][self.corners]
        h_old = u[:n_old][old.dof[old.mesh.t]]
        around = np.zeros(n_old)  # over all the elements at an old dof, its periodic images' too
        np.maximum.at(around, old.dof[old.mesh.t], np.broadcast_to(h_old.max(0) - h_old.min(0), old.mesh.t.shape))
        # a point on an old edge: the variation along that edge, whichever element located it
        on = w > 1e-10
        h_var = np.where(copy, around[self.pick], np.where(on, v, -np.inf).max(0) - np.where(on, v, np.inf).min(0))
        h = out[:n_new]
        if held is not None and len(held):
            h_var[held[held < n_new]] = 0.0
        mine = slice(None) if part is None else slice(0, self.old_owned)  # each dof's mass counted once
        defect = _dot(part, old_mass[mine], u[:n_old][mine]) - _dot(part, new_mass[:n_new], h)
        weight = _dot(part, new_mass[:n_new], h_var)
        if defect and weight > 0:
            h += defect * h_var / weight
        lowest = float(h.min(initial=np.inf)) if part is None else part.min(h)
        if lowest <= 0:
            raise AdaptError(f"the transfer to the adapted mesh made h <= 0 ({lowest:.3g})")
        return out if part is None else part.layout.gather(out)


def _dot(part, a: np.ndarray, b: np.ndarray) -> float:
    """a . b, summed over the ranks of a distributed mesh's ``part``."""
    return float(a @ b) if part is None else part.sum(np.array([a @ b]))


def _owned_points(old: Domain, new: Domain, k: int) -> np.ndarray:
    """(2, k): a point of each owned dof of the piece ``new`` that the old piece holds: of its
    periodic images, the one nearest an old node (an image on the far side of a seam may lie
    outside this rank's cells)."""
    nodes = np.flatnonzero(new.dof < k)
    d, _ = cKDTree(old.mesh.p.T).query(new.mesh.p[:, nodes].T)
    order = np.lexsort((d, new.dof[nodes]))  # by dof, the nearest image first
    first = order[np.searchsorted(new.dof[nodes][order], np.arange(k))]
    return new.mesh.p[:, nodes[first]]


def transfer(old: Domain, new: Domain, u: np.ndarray, old_mass: np.ndarray, new_mass: np.ndarray,
             held: np.ndarray | None = None) -> np.ndarray:
    """One state u = (h, A) from the dofs of ``old`` to those of ``new`` (``Transfer``)."""
    return Transfer(old, new)(u, old_mass, new_mass, held)


def transfer_errors(old: Domain, new: Domain, u_old: np.ndarray, u_new: np.ndarray, atol: float,
                    rtol: float) -> np.ndarray:
    """What a transfer changed at each old dof, in the step error's units: the larger over h and A
    of |u_new(x) - u_old(x)| / (atol + rtol |u_old|), u_new interpolated at the old dof (0 where
    the new mesh contains the old one's function exactly, and at a dof the new mesh cannot locate);
    on a distributed mesh, at this rank's owned dofs."""
    part = getattr(old, "part", None)
    k = old.ndof if part is None else part.owned  # a distributed mesh's: at the owned dofs
    elem, w = locate(new.mesh, old.dof_coords if part is None else _owned_points(new, old, k))
    ok = elem >= 0
    out = np.zeros(k)
    for off_old, off_new in ((0, 0), (old.ndof, new.ndof)):
        v = u_new[off_new:off_new + new.ndof][new.dof[new.mesh.t[:, elem[ok]]]]
        back = (w[:, ok] * v).sum(0)
        ref = u_old[off_old:off_old + k][ok]
        out[ok] = np.maximum(out[ok], np.abs(back - ref) / (atol + rtol * np.abs(ref)))
    return out


def dof_sizes(domain: Domain) -> np.ndarray:
    """The size h_T = sqrt(2 |T|) of the smallest element at each dof."""
    mesh = domain.mesh
    node = np.full(mesh.p.shape[1], np.inf)
    np.minimum.at(node, mesh.t, np.broadcast_to(element_sizes(mesh.p, mesh.t), mesh.t.shape))
    out = np.full(domain.ndof, np.inf)
    np.minimum.at(out, domain.dof, node)
    return out
