"""The Newton correction's linear solve J du = -R with PETSc, on one or many MPI ranks.

The mesh and J are replicated (ranks.py); the solve is distributed. The nodes are split among
the ranks by a graph partitioner (PT-Scotch through PETSc's MatPartitioning, on the node graph)
and renumbered so that each rank owns a contiguous block of PETSc's unknowns: its nodes' h, then
their A. Each rank copies its rows of the four blocks into an MPIAIJ matrix and PETSc solves

    GMRES (right-preconditioned, stopped on the true residual) with PCFIELDSPLIT, multiplicative:
    z_h = BoomerAMG(J_hh) r_h,   z_A = BoomerAMG(J_AA) (r_A - J_Ah z_h)

the serial path's block Gauss-Seidel (linalg.py) with hypre's AMG on both blocks. Every
``solver.petsc_options`` entry is a PETSc option under the prefix ``fa_`` (``ksp_type``,
``fieldsplit_h_pc_hypre_boomeramg_strong_threshold``, ...), checked before a run starts
(``check_options``). The solution is gathered on every rank: all go on with the same state.
"""
from __future__ import annotations

import ctypes
import functools
import os
import time

import numpy as np

from .. import ranks
from ..errors import InputError
from .assembly import Blocks
from .linalg import LinearReport, LinearSolveError
from .petsc_options import DEFAULT_OPTIONS, PREFIX, library, parse_options, unused

_CHECKED: set = set()  # option strings already checked in this process

# wall seconds of this rank's parts of the solves, summed over every solver of the process (an
# adaptive run makes one per mesh): partition and layout, copying J into PETSc, the
# preconditioner's set-up, the Krylov iterations, gathering the solution (benchmarks/scaling.py)
SECONDS = dict(layout=0.0, copy=0.0, pc_setup=0.0, ksp_solve=0.0, gather=0.0)


def petsc():
    """petsc4py's PETSc module, initialised (an InputError naming solver.backend if it is missing)."""
    ranks.petsc_path()
    try:
        import petsc4py
        petsc4py.init()
        from petsc4py import PETSc
    except Exception as exc:  # missing, or built for another numpy (ValueError: dtype size changed)
        raise InputError(f"solver.backend = petsc: petsc4py does not import in this Python ({type(exc).__name__}:"
                         f" {exc}); docs/parallel.md says how to install it") from None
    return PETSc


class Layout:
    """Which rank owns which node (``part``), and every node's PETSc unknowns (``h``, ``A``):
    rank by rank, each rank's nodes' h then their A, nodes in ascending order."""

    def __init__(self, part: np.ndarray, comm):
        n, size, rank = len(part), comm.getSize(), comm.getRank()
        counts = np.bincount(part, minlength=size)
        if size > 1 and counts.min() == 0:
            raise LinearSolveError(f"the mesh's {n} nodes do not give each of {size} ranks a share")
        order = np.argsort(part, kind="stable")
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self.h = np.empty(n, np.int64)
        self.h[order] = np.repeat(2 * first, counts) + np.arange(n) - np.repeat(first, counts)
        self.A = self.h + counts[part]
        self.part, self.comm, self.counts, self.n, self.total = part, comm, counts, n, n
        self.mine = part == rank
        self.own = np.flatnonzero(self.mine)  # ascending: PETSc's local order
        self.start = int(2 * first[rank])
        self._buffer = np.empty(2 * n)

    @classmethod
    def of_graph(cls, indptr: np.ndarray, indices: np.ndarray, comm) -> Layout:
        """PT-Scotch's owners on the node graph (indptr, indices); on one rank, all of them."""
        n = len(indptr) - 1
        return cls(_partition(indptr, indices, comm) if comm.getSize() > 1 else np.zeros(n, np.int64), comm)

    def gather(self, local: np.ndarray) -> np.ndarray:
        """The whole vector (h then A, node order) on every rank, from each rank's own unknowns
        (its nodes' h, then their A)."""
        self.comm.tompi4py().Allgatherv(local, [self._buffer, 2 * self.counts])
        return np.concatenate([self._buffer[self.h], self._buffer[self.A]])

    def rows(self, indptr: np.ndarray, indices: np.ndarray):
        """This rank's rows of [[hh, hA], [Ah, AA]] (one pattern) as a local CSR with PETSc's
        column numbers: (row pointer, columns, and for each block the entries it fills and the
        block data they come from)."""
        own = self.own
        mine = np.zeros(self.n, bool)
        mine[own] = True
        slots = np.flatnonzero(np.repeat(mine, np.diff(indptr)))  # the CSR entries of this rank's rows
        local = np.repeat(np.arange(len(own)), np.diff(indptr)[own])
        cols = indices[slots]
        k = len(own)
        row = np.concatenate([local, local, local + k, local + k])
        col = np.concatenate([self.h[cols], self.A[cols], self.h[cols], self.A[cols]])
        order = np.lexsort((col, row))
        where = np.empty(len(order), np.int64)
        where[order] = np.arange(len(order))
        m = len(slots)
        src = None if m == len(indices) else slots  # one rank: every entry, in order
        fills = [(where[b * m:(b + 1) * m], src) for b in range(4)]
        pointer = np.concatenate([[0], np.cumsum(np.bincount(row, minlength=2 * k))])
        return pointer, col[order], fills


def _fixed_scotch_seed() -> None:
    """Scotch draws its random numbers from a seed of the clock unless built with a fixed one
    (Debian's is not), and its threads race: the same mesh would be split differently in every
    run, and hypre's hierarchies with it. Seeded and on one thread, the same run on the same ranks
    gives the same bits."""
    os.environ["SCOTCH_PTHREAD_NUMBER"] = "1"  # read by every Scotch call
    for name in ("libptscotch-7.0.so", "libscotch-7.0.so"):
        try:
            lib = ctypes.CDLL(name)
            lib.SCOTCH_randomSeed(ctypes.c_long(1))
            lib.SCOTCH_randomReset()
        except (OSError, AttributeError):
            continue


def _partition(indptr, indices, comm) -> np.ndarray:
    """The owner of every node, on every rank: PT-Scotch on the node graph (held by every rank),
    given to it in contiguous blocks."""
    n, size, rank = len(indptr) - 1, comm.getSize(), comm.getRank()
    lo, hi = rank * n // size, (rank + 1) * n // size
    mine = _partition_rows(indptr[lo:hi + 1] - indptr[lo], indices[indptr[lo]:indptr[hi]], n, comm, gather=False)
    return np.concatenate(comm.tompi4py().allgather(mine))


@functools.lru_cache(maxsize=1)
def _petsc_library() -> str:
    """The path of the PETSc library this process's petsc4py runs on (dlopen gives its handle)."""
    petsc()
    with open("/proc/self/maps") as maps:
        for line in maps:
            path = line.split()[-1]
            if os.path.basename(path).startswith("libpetsc") and ".so" in path:
                return path
    raise RuntimeError("petsc4py's PETSc library is not among this process's mapped files")


def _set_vertex_weights(partitioner, weights: np.ndarray) -> None:
    """``MatPartitioningSetVertexWeights``, which petsc4py 3.18 does not wrap, called in PETSc's
    library itself; PETSc takes the array (and frees it), so it is PETSc's own memory."""
    lib = ctypes.CDLL(_petsc_library())
    buf = ctypes.c_void_p()
    nbytes = max(1, weights.nbytes)
    lib.PetscMallocA.restype = lib.MatPartitioningSetVertexWeights.restype = ctypes.c_int
    # PetscMallocA(n, clear, lineno, function, file, bytes, &ptr): PetscMalloc1's expansion
    err = lib.PetscMallocA(ctypes.c_int(1), ctypes.c_int(0), ctypes.c_int(0), b"fem_avalanche", b"petsc.py",
                           ctypes.c_size_t(nbytes), ctypes.byref(buf))
    if err or not buf.value:
        raise MemoryError(f"PETSc could not allocate {nbytes} bytes for the partition's weights")
    ctypes.memmove(buf, weights.ctypes.data, weights.nbytes)
    err = lib.MatPartitioningSetVertexWeights(ctypes.c_void_p(partitioner.handle), buf)
    if err:
        raise RuntimeError(f"MatPartitioningSetVertexWeights failed (PETSc error {err})")


def _partition_rows(ptr, cols, n, comm, gather: bool = True, weights=None):
    """PT-Scotch's owners of this rank's contiguous block of the graph's n rows (``ptr``, ``cols``:
    the block's CSR, global columns; ``weights``: the block's rows' integer weights). ``gather``:
    every node's owner, on rank 0 (None on the others); else this block's."""
    PETSc = petsc()
    rows = len(ptr) - 1
    graph = PETSc.Mat().createAIJ(size=((rows, n), (rows, n)), csr=(np.asarray(ptr, PETSc.IntType),
                                  np.asarray(cols, PETSc.IntType), np.ones(len(cols))), comm=comm).convert("mpiadj")
    _fixed_scotch_seed()
    partitioner = PETSc.MatPartitioning().create(comm=comm)
    partitioner.setType("ptscotch")
    partitioner.setAdjacency(graph)
    if weights is not None:
        _set_vertex_weights(partitioner, np.asarray(weights, PETSc.IntType))
    owners = PETSc.IS().create(comm=comm)
    partitioner.apply(owners)
    mine = np.asarray(owners.getIndices(), np.int64)
    partitioner.destroy(), graph.destroy(), owners.destroy()
    if not gather:
        return mine
    parts = comm.tompi4py().gather(mine, root=0)
    return np.concatenate(parts) if parts is not None else None


class PETScLinearSolver:
    """``LinearSolver``'s interface (``new_step``, ``solve``, ``reset``) on PETSc: GMRES + fieldsplit
    BoomerAMG by default, any KSP/PC through ``options``. The preconditioner is built at a step's
    first solve and kept, as the serial path keeps J_AA's, for ``reuse_steps`` steps, or until dt has
    changed by more than 2x, a solve needs more than twice the iterations of the first, a solve
    failed or the run wrote a checkpoint (``reset``)."""

    method = "petsc"

    def __init__(self, rtol: float = 1e-9, maxiter: int = 400, options: dict | None = None, reuse_steps: int = 10):
        self.PETSc = petsc()
        self.comm = self.PETSc.COMM_WORLD
        self.rtol, self.maxiter, self.reuse_steps = rtol, maxiter, reuse_steps
        self.options = {**DEFAULT_OPTIONS, **{k: str(v) for k, v in (options or {}).items()}}
        self._key: tuple | None = None
        self.A_preconditioner = None
        self.reset()

    @classmethod
    def from_options(cls, s) -> PETScLinearSolver:
        """From the ``[solver]`` section, its ``petsc_options`` checked (once per process)."""
        options = checked_options(s.petsc_options)
        return cls(s.krylov_rtol, s.krylov_maxiter, options, s.amg_reuse_steps)

    def reset(self):
        """Build the preconditioner anew at the next solve."""
        self._fresh, self._base_its, self._age, self._dt = True, None, 0, None
        self._pc_values = self._restored = None  # the values it was built from; a restart's to build it from

    def save(self, stop: bool) -> dict:
        """The checkpoint's arrays of the solver: at an output time none (the preconditioner is
        built anew, ``reset``); a stop's (``stop``): every rank's values of the matrix the kept
        preconditioner came from (collective), its age, dt and first iterations, so that a
        restart on as many ranks rebuilds it (``restore``); on another rank count hypre's AMG is
        another one."""
        if not stop:
            self.reset()
            return {}
        if self._fresh or self._pc_values is None:
            return {}
        kept = dict(pc_age=self._age, pc_dt=np.nan if self._dt is None else self._dt,
                    pc_base_its=-1 if self._base_its is None else self._base_its)
        if getattr(self.layout, "distributed", False):  # each rank's values in its own piece
            return dict(kept, pc_petsc_own=self._pc_values, pc_petsc_own_key=self._pattern_key())
        comm = self.comm.tompi4py()  # the parts and checksums on rank 0, which writes
        parts, keys = comm.gather(self._pc_values, root=0), comm.gather(self._pattern_key(), root=0)
        data = np.concatenate(parts) if parts is not None else np.zeros(0)
        counts = np.array([len(x) for x in parts]) if parts is not None else np.zeros(0, np.int64)
        return dict(kept, pc_petsc_values=data, pc_petsc_counts=counts,
                    pc_petsc_keys=np.array(keys or [], np.int64))

    def restore(self, arrays: dict, n: int):
        """Rebuild at the first solve what ``save`` saved on as many ranks; else build anew."""
        self.reset()
        if "pc_petsc_own" in arrays:  # a distributed mesh's piece of this rank
            self._restored = (np.asarray(arrays["pc_petsc_own"], dtype=float), int(arrays["pc_petsc_own_key"]))
        else:
            counts = arrays.get("pc_petsc_counts")
            if counts is None or len(counts) != self.comm.getSize():
                return
            rank = self.comm.getRank()
            start = int(np.sum(counts[:rank]))
            self._restored = (np.asarray(arrays["pc_petsc_values"][start:start + int(counts[rank])], dtype=float),
                              int(arrays["pc_petsc_keys"][rank]))
        self._age, dt, its = int(arrays["pc_age"]), float(arrays["pc_dt"]), int(arrays["pc_base_its"])
        self._dt, self._base_its = (None if np.isnan(dt) else dt), (None if its < 0 else its)

    def new_step(self, dt: float):
        self._age += 1
        if self._dt is None or not 0.5 <= dt / self._dt <= 2.0 or self._age > self.reuse_steps:
            self.reset()
            self._dt = dt

    def _setup(self, J: Blocks):
        PETSc, K = self.PETSc, J.hh
        key = (J.n, K.nnz, hash(K.indices.tobytes()))
        if key == self._key:
            return
        start = time.perf_counter()
        self.layout = L = J.owner if J.owner is not None else Layout.of_graph(K.indptr, K.indices, self.comm)
        self.pointer, self.cols, self.fills = L.rows(K.indptr, K.indices)
        self.pointer = self.pointer.astype(PETSc.IntType)
        self.cols = self.cols.astype(PETSc.IntType)
        self.data = np.zeros(len(self.cols))
        N, k = 2 * L.total, 2 * len(L.own)
        if self.comm.getSize() == 1:  # PETSc's matrix holds self.data itself: its values are set in place
            self.mat = PETSc.Mat().createAIJWithArrays((N, N), (self.pointer, self.cols, self.data), comm=self.comm)
        else:
            self.mat = PETSc.Mat().createAIJ(size=((k, N), (k, N)), csr=(self.pointer, self.cols, self.data),
                                             comm=self.comm)
        self.b, self.x = self.mat.createVecs()
        self.r = self.b.duplicate()
        self.ksp = _ksp(PETSc, self.comm, self.mat, self.options, L)
        self._key, self._fresh = key, True
        SECONDS["layout"] += time.perf_counter() - start

    @property
    def ghosts(self) -> int:
        """Unknowns of other ranks that this rank's rows couple to: what a product with J receives."""
        lo, hi = self.mat.getOwnershipRange()
        cols = np.unique(self.cols)
        return int(np.count_nonzero((cols < lo) | (cols >= hi)))

    def solve(self, J: Blocks, b: np.ndarray, rtol: float | None = None) -> tuple[np.ndarray, LinearReport]:
        """x with J x = b to the true relative residual ``rtol`` (default: the solver's)."""
        self._setup(J)
        L, n, clock = self.layout, J.n, time.perf_counter()
        blocks = (J.hh.data, J.hA.data, J.Ah.data, J.AA.data)
        if self._restored is not None and self._restored[1] == self._pattern_key():  # this rank's rows, as saved
            self._rebuild(self._restored[0])  # the preconditioner of the run before the stop, then this J
        self._restored = None
        for (dest, src), values in zip(self.fills, blocks):
            self.data[dest] = values if src is None else values[src]
        self._load(self.data)
        self.b.setArray(np.concatenate([b[:n][L.own], b[n:][L.own]]))
        bnorm = self.b.norm()
        if bnorm == 0.0:
            return np.zeros_like(b), LinearReport("petsc", 0, 0.0)
        tol = self.rtol if rtol is None else max(rtol, self.rtol)
        self.ksp.setTolerances(rtol=tol, atol=0.0, max_it=self.maxiter)
        if self._fresh:  # a new operator to KSP: its next set-up builds the preconditioner from this J
            self.ksp.setOperators(self.mat)
            self._pc_values = self.data.copy()
        self.ksp.getPC().setReusePreconditioner(not self._fresh)
        self._fresh = False
        clock = self._lap("copy", clock)
        try:
            self.ksp.setUp()
            if self.ksp.getPC().getType() == "fieldsplit":  # else the blocks' AMG is set up at first use
                for sub in self.ksp.getPC().getFieldSplitSubKSP():
                    sub.setUp()
            clock = self._lap("pc_setup", clock)
            self.ksp.solve(self.b, self.x)
        except self.PETSc.Error as exc:
            self.reset()
            raise LinearSolveError(f"PETSc's solve failed (error {exc.ierr})") from None
        its = self.ksp.getIterationNumber()
        clock = self._lap("ksp_solve", clock)
        self.mat.mult(self.x, self.r)
        self.r.aypx(-1.0, self.b)  # r = b - J x: the true residual, whatever the KSP stopped on
        res = self.r.norm() / bnorm
        if not np.isfinite(res) or res > 10.0 * tol:
            self.reset()
            raise LinearSolveError(f"PETSc's {self.ksp.getType()} did not converge: true relative residual"
                                   f" {res:.2e} after {its} iterations (rtol {tol:.1e}, reason"
                                   f" {self.ksp.getConvergedReason()})")
        if self._base_its is None:
            self._base_its = its
        elif its > 2 * self._base_its + 2:
            self.reset()
        x = L.gather(self.x.getArray(readonly=True))
        self._lap("gather", clock)
        return x, LinearReport("petsc", its, float(res))

    def close(self):
        """Free PETSc's matrix, vectors and KSP with hypre's hierarchies (a new mesh's solver replaces this)."""
        for name in ("ksp", "mat", "b", "x", "r"):
            if getattr(self, name, None) is not None:
                getattr(self, name).destroy()
        self.ksp = self.mat = self.b = self.x = self.r = self._key = None

    def _pattern_key(self) -> int:  # a checksum of this rank's rows: the same partition of the same mesh
        cols = self.cols.astype(np.int64)
        return int(np.sum(cols * (np.arange(len(cols)) % 1009 + 1)) % (2**61 - 1)) + len(cols)

    def _load(self, values: np.ndarray):
        """The matrix's values: this rank's rows, every entry of the pattern (no zeroing)."""
        if self.comm.getSize() == 1:
            if values is not self.data:
                self.data[:] = values
        else:
            values = np.ascontiguousarray(values, dtype=np.float64)
            update = _update_function(self.PETSc)
            # the values straight into PETSc's own arrays, where MatSetValuesCSR searches for
            # every entry's place (docs/parallel.md: the copy's cost)
            if update is None or update(self.mat.handle, values.ctypes.data) != 0:
                self.mat.setValuesCSR(self.pointer, self.cols, values)
        self.mat.assemble()  # also tells the KSP that the values changed

    def _rebuild(self, values: np.ndarray):
        """Set the preconditioner up from these values of this rank's rows, and keep it."""
        self._load(values)
        self.ksp.setOperators(self.mat)
        self.ksp.getPC().setReusePreconditioner(False)
        try:
            self.ksp.setUp()
            if self.ksp.getPC().getType() == "fieldsplit":
                for sub in self.ksp.getPC().getFieldSplitSubKSP():
                    sub.setUp()
        except self.PETSc.Error as exc:
            self.reset()
            raise LinearSolveError(f"PETSc's preconditioner set-up failed (error {exc.ierr})") from None
        self._pc_values, self._fresh = values.copy(), False

    def _lap(self, part: str, since: float) -> float:
        now = time.perf_counter()
        SECONDS[part] += now - since
        return now


@functools.cache
def _update_function(PETSc):
    """PETSc's MatUpdateMPIAIJWithArray, which petsc4py does not wrap: an MPIAIJ matrix's new
    values in the (sorted) CSR order it was made with; None where the library is not found."""
    update = getattr(library(PETSc), "MatUpdateMPIAIJWithArray", None)
    if update is not None:
        update.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    return update


def _ksp(PETSc, comm, mat, options: dict, layout: Layout):
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(PREFIX)
    ksp.setOperators(mat)
    opts = PETSc.Options()
    for k, v in options.items():
        opts[PREFIX + k] = v
    if options.get("pc_type") == "fieldsplit":
        k = len(layout.own)
        fields = [PETSc.IS().createStride(k, layout.start + f * k, 1, comm=comm) for f in (0, 1)]
        ksp.getPC().setType("fieldsplit")
        ksp.getPC().setFieldSplitIS(("h", fields[0]), ("A", fields[1]))
    ksp.setFromOptions()
    return ksp


def checked_options(text: str) -> dict:
    """``parse_options(text)``, checked the first time this process sees ``text``."""
    options = parse_options(text)
    if text not in _CHECKED:
        check_options(options)
        _CHECKED.add(text)
    return options


def check_options(options: dict) -> None:
    """Refuse (InputError naming ``solver.petsc_options.KEY``) an option PETSc does not take: one
    whose value it rejects, or one that a solve of a small system of this kind never reads."""
    PETSc = petsc()
    import scipy.sparse as sp
    n = 8  # a 1D Laplacian per block, coupled: the smallest system with the run's structure
    K = sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    C = sp.csr_matrix((0.1 * np.ones(K.nnz), K.indices, K.indptr), shape=K.shape)
    J = Blocks(K, C, C.copy(), K.copy())
    for key in list(options) + [None]:  # each alone (to name it), then all together
        trial = {key: options[key]} if key is not None else dict(options)
        name = f"solver.petsc_options.{key}" if key is not None else "solver.petsc_options"
        try:
            PETScLinearSolver(1e-8, 200, trial).solve(J, np.ones(2 * n))
            if key is not None and unused(PETSc, PREFIX + key):
                raise InputError(f"{name}: not an option PETSc reads for this solver (the prefix {PREFIX} is"
                                 " added; PETSc's -help lists the KSP's and PC's options)")
        except (PETSc.Error, LinearSolveError) as exc:
            raise InputError(f"{name} = {trial.get(key, '')!r}: PETSc refuses it"
                             f" ({getattr(exc, 'ierr', exc)})") from None
        finally:
            opts = PETSc.Options()
            for k in {**DEFAULT_OPTIONS, **trial}:
                if opts.hasName(PREFIX + k):
                    opts.delValue(PREFIX + k)
