"""Linear solves for the Newton correction: J du = -R, with J in 2x2 blocks (h, A).

``direct``: SuperLU on the assembled block matrix (small problems).
``amg``: restarted GMRES, right-preconditioned by a block lower-triangular (Gauss-Seidel)
sweep whose diagonal blocks are approximated by a classical Ruge-Stueben V-cycle (J_hh) and,
mostly, symmetric Gauss-Seidel (J_AA)::

    z_h = AMG(J_hh) r_h,   z_A = AMG(J_AA) (r_A - J_Ah z_h)

J_hh is exactly diagonal on the static deposit (A = 0: no transport), so its AMG works on the
active rows only and the rest is a diagonal solve; that hierarchy is small and built anew every
time step. J_AA (a screened Laplacian, m (a0/dt - f_A) + L) changes slowly: its preconditioner (one
or two symmetric Gauss-Seidel sweeps when the block is close enough to its diagonal, max_i
sum_j!=i max(-a_ij, 0) / a_ii < SGS_MAX_RHO, as it is for small dt, else an AMG V-cycle; a
consistent mass's positive couplings do not count, ``_coupling``) is
kept for ``reuse_steps`` steps, or until dt has changed by more than a factor 2, a solve
failed, or the run wrote an output checkpoint. A restarted run repeats the uninterrupted one: from
an output checkpoint both start afresh; a stop's checkpoint holds the matrices the kept
preconditioners were built from (``save``), and the restart rebuilds them (``restore``).
Convergence is judged on the true residual ||b - J x|| / ||b|| recomputed after GMRES, never
on GMRES's own estimate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyamg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from pyamg.relaxation.relaxation import gauss_seidel
from scipy.sparse.csgraph import reverse_cuthill_mckee

from ..errors import SolveError
from .assembly import Blocks, csr_dot

# J_AA's preconditioner is symmetric Gauss-Seidel when max_i sum_j!=i |a_ij| / a_ii is below
# SGS_MAX_RHO: the AMG set-up it saves is worth more than the Krylov iterations it costs. Above
# SGS_TWO_SWEEPS_RHO it takes two sweeps, which pay there and not below (the fluidized benchmark's
# measurements: docs/performance.md).
SGS_MAX_RHO = 0.9
SGS_TWO_SWEEPS_RHO = 0.8


class LinearSolveError(SolveError):
    pass


@dataclass
class LinearReport:
    method: str
    iterations: int
    residual: float  # true relative residual


class LinearSolver:
    """Chooses direct or AMG-GMRES from options (data), keeps the AMG hierarchy for a step.

    Parameters
    ----------
    method : str
        "auto" (direct up to ``direct_max_dofs``), "direct" or "amg".
    direct_max_dofs : int
        The largest system "auto" solves directly.
    rtol : float
        GMRES's relative residual.
    maxiter, restart : int
        GMRES's iterations and restart length.
    reuse_steps : int
        Steps an AMG hierarchy is kept.
    """

    def __init__(self, method: str = "auto", direct_max_dofs: int = 5000, rtol: float = 1e-9,
                 maxiter: int = 400, restart: int = 30, reuse_steps: int = 10):
        if method not in ("auto", "direct", "amg"):
            raise ValueError(f"solver.linear must be 'auto', 'direct' or 'amg', got {method!r}")
        self.method, self.direct_max_dofs = method, direct_max_dofs
        self.rtol, self.maxiter, self.restart, self.reuse_steps = rtol, maxiter, restart, reuse_steps
        self._order: tuple | None = None  # (pattern key, permutation, the CSC gather) of the direct solver
        self.reset()

    @classmethod
    def from_options(cls, s) -> LinearSolver:
        """From the ``[solver]`` section (settings.SolverOptions)."""
        return cls(s.linear, s.direct_max_dofs, s.krylov_rtol, s.krylov_maxiter, reuse_steps=s.amg_reuse_steps)

    def choose(self, ndofs: int) -> str:
        if self.method != "auto":
            return self.method
        return "direct" if ndofs <= self.direct_max_dofs else "amg"

    def reset(self):
        """Forget every hierarchy (called at checkpoints: a restart starts from this state)."""
        self._amg_A, self._amg_h, self._age, self._dt, self._dt_now = None, None, 0, None, None
        self._source_A = self._source_h = None  # the matrices the hierarchies were built from
        self._base_its = None  # Krylov iterations of the first solve with the current hierarchies

    def new_step(self, dt: float):
        """A new time step (or a retry) of size dt: drop the hierarchies that are due, that is after
        ``reuse_steps`` steps or when dt has changed by more than 2x (J_hh's also when its active
        rows change, or when a solve needs more than twice the iterations it first did)."""
        self._dt_now = dt
        self._age += 1
        if (self._dt is not None and not (0.5 <= dt / self._dt <= 2.0)) or self._age > self.reuse_steps:
            self._amg_A = self._amg_h = None

    def solve(self, J: Blocks, b: np.ndarray, rtol: float | None = None) -> tuple[np.ndarray, LinearReport]:
        """x with J x = b: exactly (direct), or to the relative residual ``rtol`` (default: the
        solver's; GMRES + AMG), checked on the true residual."""
        method = self.choose(2 * J.n)
        if method == "direct":
            x = self._direct(J, b)
            r = np.linalg.norm(b - J.matvec(x)) / max(float(np.linalg.norm(b)), 1e-300)
            if not np.all(np.isfinite(x)):
                raise LinearSolveError("direct solve produced non-finite values (singular Jacobian?)")
            return x, LinearReport("direct", 1, float(r))
        return self._gmres(J, b, self.rtol if rtol is None else max(rtol, self.rtol))

    def _direct(self, J: Blocks, b: np.ndarray) -> np.ndarray:
        if not all(_same_pattern(K, J.hh) for K in (J.hA, J.Ah, J.AA)):  # blocks not built by P1System
            p = _renumbering(J)
            M = J.full()[p][:, p].tocsc()
        else:
            key = (J.n, J.hh.nnz, hash(J.hh.indices.tobytes()))
            if self._order is None or self._order[0] != key:
                # where each entry of the four blocks' data lands in the renumbered CSC matrix: found
                # once per pattern, so that a solve gathers the values instead of stacking and slicing
                p, nnz = _renumbering(J), J.hh.nnz
                codes = [sp.csr_matrix((np.arange(k * nnz, (k + 1) * nnz) + 1.0, K.indices, K.indptr), shape=K.shape)
                         for k, K in enumerate((J.hh, J.hA, J.Ah, J.AA))]
                P = sp.bmat([codes[:2], codes[2:]], format="csr")[p][:, p].tocsc()
                self._order = (key, p, P.indices, P.indptr, P.data.astype(np.int64) - 1)
            _, p, indices, indptr, gather = self._order
            data = np.concatenate([J.hh.data, J.hA.data, J.Ah.data, J.AA.data])[gather]
            M = sp.csc_matrix((data, indices, indptr), shape=(2 * J.n, 2 * J.n))
        x = np.empty_like(b)
        try:
            x[p] = spla.splu(M, permc_spec="MMD_AT_PLUS_A").solve(b[p])
        except (RuntimeError, MemoryError) as exc:  # SuperLU: "Factor is exactly singular", out of memory
            raise LinearSolveError(f"direct solve failed ({exc})") from None
        return x

    @property
    def A_preconditioner(self):
        """The preconditioner of the A-block kept for the coming solves (None before the first):
        ``SymmetricGaussSeidel`` where J_AA is diagonally dominant enough, else a V-cycle."""
        return self._amg_A

    def _hierarchies(self, J: Blocks):
        if self._amg_A is None:
            self._build_A(J.AA)
            self._age, self._dt = 0, self._dt_now
        K = J.hh
        rows = np.repeat(np.arange(K.shape[0]), np.diff(K.indptr))
        active = np.zeros(K.shape[0], bool)
        active[rows[(K.data != 0.0) & (K.indices != rows)]] = True
        idx = np.flatnonzero(active)
        if self._amg_h is None or not np.array_equal(idx, self._amg_h[0]):
            self._build_h(K, idx)
            self._base_its = None
        # the static rows are diagonal: solved exactly with the current diagonal
        return self._amg_A, (*self._amg_h, K.diagonal())

    def _build_A(self, K):
        rho = _coupling(K)
        if rho < SGS_MAX_RHO:  # diagonally dominant enough (small dt): symmetric GS does
            self._amg_A = SymmetricGaussSeidel(K, 1 if rho < SGS_TWO_SWEEPS_RHO else 2)
        else:
            self._amg_A = _rs_cycle(K)
        self._source_A = K  # J is assembled into new arrays: K stays what the hierarchy was built from

    def _build_h(self, K, idx):
        # every row transports (A > 0 everywhere, as in Fig. 3 runs): K itself, not a copy
        sub = (K if len(idx) == K.shape[0] else K[idx][:, idx].tocsr()) if len(idx) else None
        ml = _rs_cycle(sub) if len(idx) > 500 else None
        lu = spla.splu(sub.tocsc()) if sub is not None and ml is None else None
        self._amg_h, self._source_h = (idx, ml, lu), K

    def close(self):
        """Nothing to free before the collector does (``PETScLinearSolver.close`` has)."""

    def save(self, stop: bool) -> dict:
        """The checkpoint's arrays of the solver. At an output time (``stop`` False) none: the
        hierarchies are forgotten, and the run and its restart both build them anew. A stop's
        (``stop``): the kept preconditioners, as the matrices they were built from, their age, dt
        and first iteration count, so that a restart rebuilds the very same ones (``restore``) and
        repeats the run that was not stopped bit for bit."""
        if not stop:
            self.reset()
            return {}
        out = dict(pc_age=self._age, pc_dt=np.nan if self._dt is None else self._dt,
                   pc_base_its=-1 if self._base_its is None else self._base_its)
        for name, K in (("A", self._source_A if self._amg_A is not None else None),
                        ("h", self._source_h if self._amg_h is not None else None)):
            if K is not None:
                out.update({f"pc_{name}_data": K.data, f"pc_{name}_indices": K.indices,
                            f"pc_{name}_indptr": K.indptr})
        if self._amg_h is not None:
            out["pc_h_rows"] = self._amg_h[0]
        return out

    def restore(self, arrays: dict, n: int):
        """Rebuild what ``save`` saved (for n nodes); without it (an output checkpoint's, or one of
        another solver) the hierarchies are built at the first solve, as after ``reset``."""
        self.reset()
        if "pc_age" not in arrays:
            return

        def matrix(name):
            if f"pc_{name}_data" not in arrays:
                return None
            K = sp.csr_matrix(tuple(arrays[f"pc_{name}_{k}"] for k in ("data", "indices", "indptr")), shape=(n, n))
            return K if K.indptr.shape == (n + 1,) else None

        K_A, K_h = matrix("A"), matrix("h")
        if K_A is not None:
            self._build_A(K_A)
        if K_h is not None:
            self._build_h(K_h, np.asarray(arrays["pc_h_rows"], dtype=np.intp))
        self._age, dt, its = int(arrays["pc_age"]), float(arrays["pc_dt"]), int(arrays["pc_base_its"])
        self._dt, self._base_its = (None if np.isnan(dt) else dt), (None if its < 0 else its)

    def _gmres(self, J: Blocks, b: np.ndarray, rtol: float):
        n = J.n
        MA, (idx, Mh, lu, dh) = self._hierarchies(J)

        def precondition(r):
            zh = r[:n] / dh  # exact on the static rows
            rows = slice(None) if len(idx) == n else idx  # all of them: no copies of r
            if len(idx):
                zh[rows] = Mh @ r[:n][rows] if Mh is not None else lu.solve(r[:n][rows])
            zA = MA @ (r[n:] - csr_dot(J.Ah, zh))
            return np.concatenate([zh, zA])

        # Right preconditioning: GMRES on J P y = b, x = P y. Its residual is the true one, so it
        # stops when J x = b is met (scipy's left-preconditioned GMRES stops on |P r| and then
        # restarts to fix the true residual: 2-3 more cycles of P per solve). GMRES ends with
        # the residual b - J P y of its answer y: kept, so that neither P y nor the true-residual
        # check costs another cycle.
        last = [None, None, None]

        def jp(v):
            z = precondition(v)
            w = J.matvec(z)
            last[:] = v.copy(), z, w
            return w

        JP = spla.LinearOperator((2 * n, 2 * n), matvec=jp, dtype=float)
        count = [0]

        def cb(_):
            count[0] += 1

        bnorm = np.linalg.norm(b)
        if bnorm == 0.0:
            return np.zeros_like(b), LinearReport("amg", 0, 0.0)
        y, info = spla.gmres(JP, b, rtol=rtol, atol=0.0, restart=self.restart,
                             maxiter=max(1, self.maxiter // self.restart), callback=cb,
                             callback_type="pr_norm")
        if last[0] is not None and np.array_equal(y, last[0]):
            x, Jx = last[1], last[2]
        else:
            x = precondition(y)
            Jx = J.matvec(x)
        r = float(np.linalg.norm(b - Jx) / bnorm)
        if not np.isfinite(r) or r > 10.0 * rtol:
            self.reset()  # a stale hierarchy may be the cause; the retry rebuilds it
            raise LinearSolveError(f"GMRES did not converge: true relative residual {r:.2e} after"
                                   f" {count[0]} iterations (rtol {rtol:.1e}, info {info})")
        if self._base_its is None:
            self._base_its = count[0]
        elif count[0] > 2 * self._base_its + 2:  # the hierarchies have aged: rebuild for the next solve
            self._amg_A = self._amg_h = None
            self._base_its = None
        return x, LinearReport("amg", count[0], r)


def _coupling(K) -> float:
    """max_i sum_j!=i max(-a_ij, 0) / a_ii: how far K is from its diagonal, counting the couplings
    of a Laplacian (negative), not those of a consistent mass matrix (positive; its D^-1 M has its
    spectrum in [1/2, 2] on any P1 mesh, so Gauss-Seidel does well on it). For an M-matrix (lumped
    masses) this is max_i sum_j!=i |a_ij| / a_ii."""
    d = K.diagonal()
    negative = sp.csr_matrix((np.minimum(K.data, 0.0), K.indices, K.indptr), shape=K.shape)
    return float(np.max(-negative.sum(1).A1 / d)) if np.all(d > 0) else np.inf


def _renumbering(J: Blocks) -> np.ndarray:
    """The direct solver's numbering of the 2n unknowns. SuperLU's minimum-degree ordering depends
    on the numbering it starts from: on gmsh's it fills in far more than on a bandwidth-reducing
    one. So: reverse Cuthill-McKee of the node graph (which all four blocks
    share), each node's h and A next to each other (2x2 blocks, which SuperLU's supernodes use)."""
    r = reverse_cuthill_mckee(J.hh.tocsr(), symmetric_mode=True)
    return np.column_stack([r, r + J.n]).ravel()


def _same_pattern(K, L) -> bool:
    return (K.indices is L.indices or np.array_equal(K.indices, L.indices)) and \
        (K.indptr is L.indptr or np.array_equal(K.indptr, L.indptr))


def _rs_cycle(K):
    """One classical Ruge-Stueben V-cycle as a preconditioner. Smoothing: symmetric Gauss-Seidel
    before and after on the finest level, as pyamg's default; on the coarser levels (about 2/3 of
    the cycle's work: RS operator complexity 2.85) one forward sweep before and one backward
    after, half the sweeps, and still a symmetric cycle for symmetric K. The coarsest level is
    solved by a sparse LU (pyamg's default pseudo-inverse costs an SVD at every build)."""

    sym = ("gauss_seidel", {"sweep": "symmetric"})
    ml = pyamg.ruge_stuben_solver(K, max_coarse=500, coarse_solver="splu",
                                  presmoother=[sym, ("gauss_seidel", {"sweep": "forward"})],
                                  postsmoother=[sym, ("gauss_seidel", {"sweep": "backward"})])
    return ml.aspreconditioner(cycle="V")


class SymmetricGaussSeidel:
    """``sweeps`` symmetric Gauss-Seidel sweeps from zero: a fixed linear preconditioner."""

    def __init__(self, K, sweeps: int = 1):

        self.K, self.sweeps, self._gs = K, sweeps, gauss_seidel

    def __matmul__(self, r):
        x = np.zeros_like(r)
        self._gs(self.K, x, np.ascontiguousarray(r), iterations=self.sweeps, sweep="symmetric")
        return x
