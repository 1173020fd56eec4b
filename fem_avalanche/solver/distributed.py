"""The distributed mesh: each MPI rank holds the cells of its own nodes and one layer of ghosts.

Rank 0 builds or reads the whole mesh once; PT-Scotch (through PETSc's MatPartitioning) splits its
dof graph into one part per rank, and each rank receives only its piece (``distribute``):

- the dofs it owns, numbered first (in the whole mesh's order), then its ghosts;
- every cell with an owned vertex (one layer of ghost cells around the owned ones), so that the
  rows of F and J of the owned dofs, assembled on these cells alone, are complete;
- the nodes of those cells (each cell keeps its own coordinates, a periodic seam's images too),
  and the boundary tags of their facets.

The piece is a ``LocalDomain``: a ``Domain`` that ``P1System`` assembles like any other, with a
``Part`` that knows the rest of the world. After the distribution no rank holds the whole mesh or
state. A vector is this rank's dofs (h's then A's); the owned entries are its own, the ghost
entries copies that ``GhostLayout.gather`` takes from their owners through a PETSc scatter after
each solve (only ghost values travel). Reductions (sums, norms, extrema) run over the owned entries and are combined
across the ranks; ``owned.WHOLE`` gives the same calls on one process holding everything.

PETSc's unknowns: rank by rank, each rank's owned dofs' h, then their A, as ``petsc.Layout``
numbers them, so the Newton correction's solve (``PETScLinearSolver``) is the replicated mesh's.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..meshing.domain import Domain
from ..meshing.meshtri import MeshTri
from .owned import Whole
from .petsc import Layout, _partition_rows, petsc


class Part(Whole):
    """This rank's share of a distributed mesh: which local dofs it owns, their numbers in the whole
    mesh and in PETSc's unknowns, and the reductions and ghost exchange over all ranks.

    Attributes
    ----------
    owned : int
        The local dofs 0 .. owned-1 are this rank's; the others are ghosts.
    natural : ndarray
        Each local dof's number in the whole mesh (rank-count independent: checkpoints, output).
    total : int
        The whole mesh's dofs.
    cells : ndarray of bool
        The local cells this rank owns (each cell of the whole mesh has one owner): its share of
        sums over cells and facets, and of the output.
    """

    distributed = True

    def __init__(self, comm, owned: int, natural: np.ndarray, index_h: np.ndarray, index_A: np.ndarray,
                 start: int, counts: np.ndarray, cells: np.ndarray):
        self.comm, self.mpi = comm, comm.tompi4py()
        self.owned, self.natural, self.cells = owned, natural, cells
        self.total = int(np.sum(counts))
        self.n = len(natural)
        self.layout = GhostLayout(self, index_h, index_A, start, counts)

    def own(self, x: np.ndarray) -> np.ndarray:
        """The owned entries of a local vector: of a dof field (length n), or of h and A (2n)."""
        k, n = self.owned, self.n
        if len(x) == n:
            return x[:k]
        return np.concatenate([x[:k], x[n:n + k]])

    def _reduce(self, value, op):
        return self.mpi.allreduce(value, op=op)

    def sum(self, x) -> float:
        from mpi4py import MPI
        return float(self._reduce(float(np.sum(x)), MPI.SUM))

    def max(self, x) -> float:
        from mpi4py import MPI
        return float(self._reduce(float(np.max(x)) if len(x) else -np.inf, MPI.MAX))

    def min(self, x) -> float:
        from mpi4py import MPI
        return float(self._reduce(float(np.min(x)) if len(x) else np.inf, MPI.MIN))

    def norm(self, x) -> float:
        from mpi4py import MPI
        x = np.asarray(x)
        return float(np.sqrt(self._reduce(float(x.dot(x)), MPI.SUM)))

    def all(self, flag: bool) -> bool:
        from mpi4py import MPI
        return bool(self._reduce(bool(flag), MPI.LAND))

    def add(self, a: np.ndarray) -> np.ndarray:
        from mpi4py import MPI
        out = np.array(a, dtype=float)
        self.mpi.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out


    def row(self, cells: int) -> dict:
        """This rank's line of ranks.csv: its dofs (owned, ghosts), its cells (owned, held), the
        values each ghost exchange receives and the exchanges so far, its peak memory (MB)."""
        import resource
        return dict(rank=self.comm.getRank(), owned_nodes=self.owned, ghost_nodes=self.n - self.owned,
                    owned_cells=int(np.count_nonzero(self.cells)), cells=cells,
                    ghost_values=self.layout.exchanged(), exchanges=self.layout.exchanges,
                    peak_memory_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


class GhostLayout:
    """``petsc.Layout``'s interface on a rank's local dofs: ``h``, ``A`` (each local dof's PETSc
    unknowns, ghosts included), ``own`` (the owned local dofs), ``start``, ``total``; ``gather``
    gives the local vector, ghosts filled, from this rank's owned unknowns."""

    distributed = True

    def __init__(self, part: Part, index_h: np.ndarray, index_A: np.ndarray, start: int, counts: np.ndarray):
        PETSc = petsc()
        comm = part.comm
        self.comm, self.counts = comm, counts
        self.h, self.A, self.start = index_h, index_A, start
        self.n, self.total = part.n, part.total
        self.own = np.arange(part.owned)
        k, N = part.owned, part.total
        self._global = PETSc.Vec().createMPI((2 * k, 2 * N), comm=comm)
        self._local = PETSc.Vec().createSeq(2 * self.n, comm=PETSc.COMM_SELF)
        source = PETSc.IS().createGeneral(np.concatenate([index_h, index_A]).astype(PETSc.IntType),
                                          comm=PETSc.COMM_SELF)
        self._scatter = PETSc.Scatter().create(self._global, source, self._local, None)
        source.destroy()
        self.exchanges = 0

    def rows(self, indptr: np.ndarray, indices: np.ndarray):
        return Layout.rows(self, indptr, indices)  # type: ignore[arg-type]  # reads h, A, own, n only

    def gather(self, owned: np.ndarray) -> np.ndarray:
        """The local vector (h then A on every local dof) from the owned unknowns (h's, then A's)."""
        PETSc = petsc()
        self.exchanges += 1
        self._global.setArray(owned)
        self._scatter.scatter(self._global, self._local, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        return self._local.getArray(readonly=True).copy()

    def exchanged(self) -> int:
        """Values this rank receives in a ``gather``: its ghosts' h and A."""
        return 2 * (self.n - len(self.own))


@dataclass
class LocalDomain(Domain):
    """This rank's piece of a distributed mesh: a ``Domain`` of its cells (the owned ones and one
    ghost layer), its dofs numbered owned first, and the ``Part`` that links it to the others.
    ``bbox``, ``nodes``, ``cells`` and ``describe()`` are the whole mesh's.

    Attributes
    ----------
    part : Part
        The owned dofs, their numbers, the ghost exchange and the reductions.
    whole : dict
        The whole mesh's bbox, description and counts (nodes, cells, dofs).
    node_natural, cell_natural : ndarray
        Each local node's and cell's number in the whole mesh.
    dof_home, cell_home : ndarray
        A distributed adapted mesh's: each local dof's and cell's home base cell (meshing.forest).
    """

    part: Any = field(default=None)
    whole: dict = field(default_factory=dict)
    node_natural: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cell_natural: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    dof_home: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    cell_home: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def bbox(self):  # type: ignore[override]  # the whole mesh's, not this piece's
        return self.whole["bbox"]

    def describe(self) -> str:
        return self.whole["describe"]

    @property
    def nodes(self) -> int:
        return self.whole["nodes"]

    @property
    def cells(self) -> int:
        return self.whole["cells"]


class Rows:
    """A matrix of the whole mesh's nodes (rows of samples: a sampling matrix), distributed: this
    rank's rows (``rows``; those whose first node it owns, all of whose nodes it holds) on its local
    nodes. ``M @ nodal`` gives every rank the whole product (each row computed once, summed)."""

    distributed = True

    def __init__(self, part: Part, rows: np.ndarray, local: sp.csr_matrix, shape: tuple):
        self.part, self.rows, self.local, self.shape = part, rows, local, shape

    def __matmul__(self, nodal: np.ndarray) -> np.ndarray:
        from mpi4py import MPI
        out = np.zeros(self.shape[0])
        out[self.rows] = self.local @ nodal
        self.part.mpi.Allreduce(MPI.IN_PLACE, out, op=MPI.SUM)
        return out

    def crossing_samples(self, nodal: np.ndarray, shift: float, n: int, periodic: bool) -> tuple:
        """(rows, values), rows ascending: of f = (M @ nodal) - shift, rows as lines of n samples,
        the samples a search for the first f <= 0 after a line's maximum reads (every f > 0, and the
        sample after each one): each rank sends only those of its rows (the avalanche's, and the
        ends of its runs of rows), not the whole lines, and no rank makes the whole lines."""
        r = self.rows  # ascending
        v = self.local @ nodal - shift
        col = r % n
        prev = np.where(col > 0, r - 1, r + n - 1 if periodic else -1)
        send = v > 0
        if len(r):
            at = np.minimum(np.searchsorted(r, prev), len(r) - 1)
            own_prev = r[at] == prev  # the sample before is this rank's too
            send |= ~own_prev | (v[at] > 0)  # the first of a run of its rows, or after an f > 0
        parts = self.part.mpi.allgather((r[send], v[send]))
        rows = np.concatenate([p[0] for p in parts]).astype(np.int64)
        values = np.concatenate([p[1] for p in parts])
        order = np.argsort(rows, kind="stable")  # each row is one rank's: no row twice
        return rows[order], values[order]

    def line_sums(self, nodal: np.ndarray, shift: float, weights: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Per line (rows as lines of len(weights) samples): sum_i weights_i (M @ nodal - shift)_i over
        the samples ``inside`` (a flat mask of the rows), summed over the ranks."""
        n = len(weights)
        r = self.rows
        v = np.where(inside[r], self.local @ nodal - shift, 0.0) * weights[r % n]
        return self.part.add(np.bincount(r // n, v, minlength=self.shape[0] // n))


def _dof_graph(domain: Domain) -> sp.csr_matrix:
    t = domain.dof[domain.mesh.t]
    rows, cols = np.repeat(t, 3, axis=0).ravel(), np.tile(t, (3, 1)).ravel()
    n = domain.ndof
    return sp.csr_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n, n))


def distribute(domain: Domain | None, comm=None, fields: dict | None = None,
               samplers: dict | None = None) -> tuple[LocalDomain, dict, dict]:
    """This rank's piece of the whole ``domain``, and its share of fields and samplers. Collective.

    Parameters
    ----------
    domain : Domain or None
        The whole mesh, on rank 0 (None on the others).
    comm : petsc4py Comm, optional
        The ranks (default: PETSc's COMM_WORLD).
    fields : dict, optional
        Name -> a dof array of the whole mesh, on rank 0.
    samplers : dict, optional
        Name -> a CSR matrix on the whole mesh's nodes whose rows each read the nodes of one cell,
        on rank 0.

    Returns
    -------
    (LocalDomain, dict, dict)
        This rank's piece, its local values of ``fields``, its ``Rows`` of ``samplers``.
    """
    PETSc = petsc()
    comm = PETSc.COMM_WORLD if comm is None else comm
    mpi, size, rank = comm.tompi4py(), comm.getSize(), comm.getRank()
    fields = fields or {}
    if rank == 0:
        if domain is None:
            raise ValueError("distribute: rank 0 must hold the whole domain")
        graph = _dof_graph(domain)
        n = graph.shape[0]
        blocks = []
        for q in range(size):
            lo, hi = q * n // size, (q + 1) * n // size
            ptr = graph.indptr[lo:hi + 1]
            blocks.append((ptr - ptr[0], graph.indices[ptr[0]:ptr[-1]]))
        del graph
    else:
        n, blocks = None, None
    n = mpi.bcast(n, root=0)
    ptr, cols = mpi.scatter(blocks, root=0)
    del blocks
    owner = _partition_rows(ptr, cols, n, comm) if size > 1 else np.zeros(n, np.int64)  # on rank 0, else None
    fewest = mpi.bcast(int(np.bincount(owner, minlength=size).min()) if rank == 0 else None, root=0)
    if fewest == 0:  # refused on every rank alike
        raise InputError(f"PT-Scotch's partition of the mesh's {n} dofs leaves one of the {size} ranks without any:"
                         " use fewer ranks")
    if rank == 0:
        assert domain is not None  # checked above
        pieces = _Pieces(domain, owner, size, fields, samplers or {})
        mine = pieces.piece(0)
        for q in range(1, size):
            mpi.send(pieces.piece(q), dest=q, tag=77)
        del pieces
    else:
        mine = mpi.recv(source=0, tag=77)
    local = _local_domain(mine, comm)
    rows = {name: Rows(local.part, r, sp.csr_matrix((v, c, ptr), shape=(len(r), local.mesh.p.shape[1])), shape)
            for name, (r, v, c, ptr, shape) in mine["samplers"].items()}
    return local, mine["fields"], rows


def _grouped(keys: np.ndarray, values: np.ndarray, size: int) -> list[np.ndarray]:
    """``values`` grouped by ``keys`` in 0 .. size-1, each group in its order in ``values``."""
    order = np.argsort(keys, kind="stable")
    bounds = np.searchsorted(keys[order], np.arange(size + 1))
    return [values[order[bounds[q]:bounds[q + 1]]] for q in range(size)]


class _Pieces:
    """Rank 0's view of the whole mesh while it hands out the pieces. Each rank's dofs, cells
    and sampler rows are sorted out once, for all ranks, so that P pieces cost one pass over the
    mesh, not P; the maps to a piece's numbers are reset after each piece, not made anew."""

    def __init__(self, domain: Domain, owner: np.ndarray, size: int, fields: dict, samplers: dict):
        self.domain, self.owner, self.size, self.fields = domain, owner, size, fields
        q = domain.quality()
        self.whole = dict(bbox=domain.bbox, describe=domain.describe(), nodes=q["nodes"], cells=q["elements"],
                          dofs=domain.ndof)
        n = domain.ndof
        self.t = domain.dof[domain.mesh.t]
        ne = self.t.shape[1]
        self.counts = np.bincount(owner, minlength=size)
        self.first = np.concatenate([[0], np.cumsum(self.counts)[:-1]])
        self.owned = _grouped(owner, np.arange(n), size)  # ascending within each rank
        self.position = np.empty(n, np.int64)  # a dof's place among its owner's dofs
        for dofs in self.owned:
            self.position[dofs] = np.arange(len(dofs))
        # a cell goes to every rank that owns one of its vertices
        pairs = np.unique(owner[self.t].astype(np.int64) * ne + np.arange(ne))
        self.cells = _grouped(pairs // ne, pairs % ne, size)
        self.cell_owner = owner[self.t.min(0)]
        # each sampler row goes to the owner of its first node's dof (all its nodes are in one cell)
        self.samplers = {}
        for name, M in samplers.items():
            M = sp.csr_matrix(M)
            rows = np.flatnonzero(np.diff(M.indptr) > 0)
            to = owner[domain.dof[M.indices[M.indptr[rows]]]]
            self.samplers[name] = (M, _grouped(to, rows, size))
        mesh = domain.mesh
        self.tagged = {tag: (mesh.facets[:, f], mesh.f2t[0, f]) for tag, f in domain.boundaries.items()}
        self._local = np.full(n, -1, np.int64)
        self._node_local = np.full(mesh.p.shape[1], -1, np.int64)
        self._is_local = np.zeros(ne, bool)

    def piece(self, q: int) -> dict:
        d, owner, t = self.domain, self.owner, self.t
        owned, cells = self.owned[q], self.cells[q]
        dofs = np.unique(t[:, cells])
        ghosts = dofs[owner[dofs] != q]
        natural = np.concatenate([owned, ghosts])
        local, node_local, is_local = self._local, self._node_local, self._is_local
        local[natural] = np.arange(len(natural))
        mt = d.mesh.t[:, cells]
        nodes = np.unique(mt)
        node_local[nodes] = np.arange(len(nodes))
        is_local[cells] = True
        index_h = 2 * self.first[owner[natural]] + self.position[natural]
        boundaries = {tag: node_local[ends[:, is_local[cell]]] for tag, (ends, cell) in self.tagged.items()}
        samplers = {}
        for name, (M, rows) in self.samplers.items():
            S = M[rows[q]]  # the entries in their order: each row's sum as on one process
            samplers[name] = (rows[q], S.data, node_local[S.indices], S.indptr, M.shape)
        out = dict(p=d.mesh.p[:, nodes], t=node_local[mt], whole=self.whole, node_natural=nodes,
                   cell_natural=cells, samplers=samplers, dof=local[d.dof[nodes]], owned=len(owned),
                   natural=natural, index_h=index_h, index_A=index_h + self.counts[owner[natural]],
                   start=int(2 * self.first[q]), counts=self.counts, cells=self.cell_owner[cells] == q,
                   boundaries=boundaries, periodic=d.periodic, source=d.source,
                   fields={k: np.asarray(v)[natural] for k, v in self.fields.items()})
        local[natural], node_local[nodes], is_local[cells] = -1, -1, False  # for the next piece
        return out


def _boundary_facets(mesh: MeshTri, tagged: dict) -> dict:
    """tag -> the facets of ``mesh`` between the node pairs ``tagged[tag]`` (2, k)."""
    nn = mesh.p.shape[1]
    keys = mesh.facets[0].astype(np.int64) * nn + mesh.facets[1]
    boundaries = {}
    for tag, ends in tagged.items():
        e = np.sort(ends, axis=0).astype(np.int64)
        boundaries[tag] = np.searchsorted(keys, e[0] * nn + e[1])
    return boundaries


def _local_domain(piece: dict, comm) -> LocalDomain:
    mesh = MeshTri(np.ascontiguousarray(piece["p"]), np.ascontiguousarray(piece["t"]))
    boundaries = _boundary_facets(mesh, piece["boundaries"])
    part = Part(comm, piece["owned"], piece["natural"], piece["index_h"], piece["index_A"], piece["start"],
                piece["counts"], piece["cells"])
    return LocalDomain(mesh=mesh, dof=piece["dof"], periodic=piece["periodic"], boundaries=boundaries,
                       source=piece["source"], part=part, whole=piece["whole"], node_natural=piece["node_natural"],
                       cell_natural=piece["cell_natural"])
