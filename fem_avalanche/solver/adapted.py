"""A distributed adapted mesh: this rank's ``LocalDomain`` of a ``Forest`` (meshing.forest).

``adapted_piece`` refines this rank's base cells with a halo (``Forest.refined``), keeps the
elements with a vertex it owns (a dof is owned by the owner of its home base cell) and numbers its
dofs, nodes and cells as the whole mesh numbers them (``forest.Numbering``), asking each ghost's
number of its owner. The piece is the fixed mesh's ``LocalDomain`` (distributed.py): owned dofs
first, then the ghosts; PETSc's unknowns rank by rank, each rank's owned dofs' h, then their A.
"""
from __future__ import annotations

import numpy as np

from ..meshing.adapt import AdaptError
from ..meshing.forest import HALO, MAX_HALO, Forest, Numbering, ask_owners, centroid_key, seam_key
from ..meshing.meshtri import MeshTri
from .distributed import LocalDomain, Part, _boundary_facets
from .petsc import _partition_rows

BALANCE = 1.05  # the largest rank's elements over the mean that rebalances the base cells


def _LOR():
    from mpi4py import MPI
    return MPI.LOR


def partition(forest: Forest, weights: np.ndarray, comm) -> np.ndarray:
    """The owner of each base cell (every rank gets all): PT-Scotch on the cells' graph, each
    cell weighted by ``weights`` (its elements), so that the ranks' elements balance."""
    size = comm.getSize()
    if size == 1:
        return np.zeros(forest.ncells, np.int64)
    n, rank = forest.ncells, comm.getRank()
    lo, hi = rank * n // size, (rank + 1) * n // size
    ptr = forest.adjacent.indptr[lo:hi + 1]
    cols = forest.adjacent.indices[ptr[0]:ptr[-1]]
    w = np.maximum(1, np.rint(weights[lo:hi])).astype(np.int64)
    owner = _partition_rows(ptr - ptr[0], cols, n, comm, gather=False, weights=w)
    return np.concatenate(comm.tompi4py().allgather(owner))


def adapted_piece(forest: Forest, owner: np.ndarray, zones, comm, halo: int = HALO) -> LocalDomain:
    """This rank's piece of the base refined to the size field of ``zones``, its base cells
    those ``owner`` gives it. Collective. Made again with a wider halo where two ranks' refinements
    disagree; an AdaptError if they still do with ``MAX_HALO`` layers."""
    for layers in range(halo, MAX_HALO + 1):
        piece = _piece(forest, owner, zones, comm, layers)
        if piece is not None:
            return piece
    raise AdaptError(f"the ranks' refinements of their base cells disagree even with {MAX_HALO} halo layers")


def _piece(forest: Forest, owner: np.ndarray, zones, comm, layers: int) -> LocalDomain | None:
    mpi, rank = comm.tompi4py(), comm.getRank()
    base = forest.base
    mine = owner == rank
    mesh, parent = forest.refined(forest.around(mine, layers), zones)
    p, t = mesh.p, mesh.t
    # dofs: the nodes' periodic images as one
    dkey_node = seam_key(p, base.bbox, base.periodic)
    dkey, node_dof = np.unique(dkey_node, return_inverse=True)
    dof_home = np.full(len(dkey), np.iinfo(np.int64).max, np.int64)
    np.minimum.at(dof_home, node_dof, forest.homes(mesh, parent, "dof"))
    dof_owner = owner[dof_home]
    owned_dof = dof_owner == rank
    # the elements this rank holds: those with a vertex it owns (its rows of F and J are then
    # complete) and those in its own base cells (its share of sums over cells and of the output)
    cells = owned_dof[node_dof[t]].any(0) | (owner[parent] == rank)
    # the numbers, home by home, of what this rank owns
    node_home = forest.homes(mesh, parent, "node")
    nkey = p[0] + 1j * p[1]
    ckey = centroid_key(p, t)
    dofs = Numbering(dof_home, dkey, owned_dof, forest.ncells, mpi)
    nodes = Numbering(node_home, nkey, owner[node_home] == rank, forest.ncells, mpi)
    cellnum = Numbering(parent, ckey, owner[parent] == rank, forest.ncells, mpi)
    # PETSc's unknowns: this rank's owned dofs in their natural order
    counts = np.array(mpi.allgather(int(owned_dof.sum())), np.int64)
    start = int(2 * counts[:rank].sum())
    own = np.flatnonzero(owned_dof)
    own = own[np.argsort(dofs.natural[own])]
    index_h = np.full(len(dkey), -1, np.int64)
    index_h[own] = start + np.arange(len(own))
    held = np.unique(node_dof[t[:, cells]])
    ghost = held[~owned_dof[held]]
    ghost_nodes = np.unique(t[:, cells])
    ghost_nodes = ghost_nodes[owner[node_home[ghost_nodes]] != rank]
    ghost_cells = np.flatnonzero(cells & (owner[parent] != rank))
    own_natural = dofs.natural[own]  # ascending

    def answer_dofs(keys):  # (natural number, PETSc's index of h) of each owned dof asked for
        nat = dofs.lookup(keys)
        return np.stack([nat, np.where(nat >= 0, start + np.searchsorted(own_natural, nat), -1)], axis=1)

    got = ask_owners(mpi, dof_owner[ghost], dkey[ghost], answer_dofs)
    dofs.natural[ghost], index_h[ghost] = got[:, 0], got[:, 1]
    nodes.natural[ghost_nodes] = ask_owners(mpi, owner[node_home[ghost_nodes]], nkey[ghost_nodes], nodes.lookup)
    cellnum.natural[ghost_cells] = ask_owners(mpi, owner[parent[ghost_cells]], ckey[ghost_cells], cellnum.lookup)
    lost = (got.size and got.min() < 0) or (nodes.natural[ghost_nodes] < 0).any() \
        or (cellnum.natural[ghost_cells] < 0).any()
    if mpi.allreduce(bool(lost), op=_LOR()):
        return None
    # the piece, in natural order: owned dofs, then ghosts; nodes and cells by their numbers
    order = np.concatenate([own, ghost[np.argsort(dofs.natural[ghost])]])
    local_dof = np.empty(len(dkey), np.int64)
    local_dof[order] = np.arange(len(order))
    ce = np.flatnonzero(cells)
    ce = ce[np.argsort(cellnum.natural[ce])]
    used = np.unique(t[:, ce])
    used = used[np.argsort(nodes.natural[used])]
    node_local = np.full(p.shape[1], -1, np.int64)
    node_local[used] = np.arange(len(used))
    local = MeshTri(np.ascontiguousarray(p[:, used]), np.ascontiguousarray(np.sort(node_local[t[:, ce]], axis=0)))
    adapter = forest.adapter
    tags = adapter._inherit_tags(local) if base.periodic != "xy" else {}
    boundaries = _boundary_facets(local, {k: v.T for k, v in tags.items()})
    index_h = index_h[order]
    owner_of = dof_owner[order]
    part = Part(comm, len(own), dofs.natural[order], index_h, index_h + counts[owner_of], start, counts,
                owner[parent[ce]] == rank)
    whole = dict(bbox=base.bbox, nodes=nodes.total, cells=cellnum.total, dofs=dofs.total,
                 describe=f"{base.source}, adapted to dx {adapter.dx_fine:g}: {cellnum.total} triangles,"
                          f" {nodes.total} nodes, distributed by base cells ({layers} halo layers)")
    return LocalDomain(mesh=local, dof=local_dof[node_dof[used]], periodic=base.periodic, boundaries=boundaries,
                       source=base.source, part=part, whole=whole, node_natural=nodes.natural[used],
                       cell_natural=cellnum.natural[ce], dof_home=dof_home[order], cell_home=parent[ce])


class Pieces:
    """An adaptive run's maker of this rank's pieces (``Adapter.pieces``): the base cells' owners,
    kept from one mesh to the next (so that a state moves between two pieces of one rank) and
    rebalanced when the largest rank holds more than ``BALANCE`` times the mean of the elements.

    Parameters
    ----------
    adapter : Adapter
        The run's; its ``pieces`` is set to this.
    comm : petsc4py Comm
        The ranks.
    """

    def __init__(self, adapter, comm):
        self.forest, self.comm, self.mpi = Forest(adapter), comm, comm.tompi4py()
        self.owner = partition(self.forest, np.ones(self.forest.ncells), comm)
        adapter.pieces = self

    def make(self, zones) -> LocalDomain:
        """This rank's piece of the base refined to the size field of ``zones``, on the current owners;
        an AdaptError (on every rank) if the whole mesh has more than adapt.max_nodes nodes."""
        piece = adapted_piece(self.forest, self.owner, zones, self.comm)
        limit = self.forest.adapter.s.max_nodes
        if piece.nodes > limit:
            raise AdaptError(f"the adaptive mesh would have more than adapt.max_nodes = {limit} nodes"
                             f" ({piece.nodes}); raise it, or coarsen adapt.dx_min or the criteria")
        return piece

    def balance(self, zones) -> None:
        """New owners for the size field of ``zones`` (its elements per base cell, estimated)."""
        self.owner = partition(self.forest, self.forest.weights(zones), self.comm)

    def imbalance(self, piece: LocalDomain) -> float:
        """The largest rank's owned elements over the mean."""
        cells = np.array(self.mpi.allgather(int(np.count_nonzero(piece.part.cells))), float)
        return float(cells.max() / max(cells.mean(), 1.0))

    def balanced(self, piece: LocalDomain, zones) -> LocalDomain:
        """``piece``, or, when it is out of balance, the same mesh on new owners (weighted by the
        elements each base cell holds now)."""
        if self.comm.getSize() == 1 or self.imbalance(piece) <= BALANCE:
            return piece
        from mpi4py import MPI
        weights = np.bincount(piece.cell_home[piece.part.cells], minlength=self.forest.ncells).astype(float)
        self.mpi.Allreduce(MPI.IN_PLACE, weights, op=MPI.SUM)
        self.owner = partition(self.forest, np.maximum(weights, 1.0), self.comm)
        return self.make(zones)

    def rebalanced_piece(self, piece: LocalDomain, zones, states: list) -> tuple[LocalDomain, list]:
        """``piece`` and the states on it, or, out of balance, the ``balanced`` one and the states
        moved there."""
        new = self.balanced(piece, zones)
        return (piece, states) if new is piece else (new, migrate(piece, new, self.owner, states))


def migrate(old: LocalDomain, new: LocalDomain, owner: np.ndarray, states: list) -> list:
    """The states (local vectors, h then A) of the piece ``old`` on the piece ``new`` of the same
    mesh: each owned dof's values go to the rank that owns its home base cell now (one exchange),
    then the ghosts are taken from their owners."""
    mpi, k, n = old.part.mpi, old.part.owned, old.part.n
    dest = owner[old.dof_home[:k]]
    order = np.argsort(dest, kind="stable")
    bounds = np.searchsorted(dest[order], np.arange(mpi.Get_size() + 1))
    values = np.vstack([np.concatenate([u[:k], u[n:n + k]]) for u in states]) if states else np.zeros((0, 2 * k))
    sent = [(old.part.natural[order[a:b]], values[:, order[a:b]], values[:, k + order[a:b]])
            for a, b in zip(bounds[:-1], bounds[1:])]
    got = mpi.alltoall(sent)
    m = new.part.owned
    mine = new.part.natural[:m]  # ascending
    out = np.full((len(states), 2 * m), np.nan)
    for natural, h, A in got:
        at = np.searchsorted(mine, natural)
        out[:, at], out[:, m + at] = h, A
    if not new.part.all(bool(np.all(np.isfinite(out)))):
        raise AdaptError("rebalancing the distributed mesh lost some dofs' values")
    return [new.part.layout.gather(row) for row in out]
