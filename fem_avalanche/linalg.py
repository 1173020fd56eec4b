"""Linear solves for the Newton correction: J du = -R, with J in 2x2 blocks (h, A).

``direct``: SuperLU on the assembled block matrix (small problems).
``amg``: restarted GMRES, right-preconditioned by a block lower-triangular (Gauss-Seidel)
sweep whose diagonal blocks are approximated by one classical Ruge-Stueben V-cycle each::

    z_h = AMG(J_hh) r_h,   z_A = AMG(J_AA) (r_A - J_Ah z_h)

The AMG hierarchies are built at the first Newton iteration of a time step and reused for the
rest of it (the Jacobian changes little within a step). Convergence is judged on the true
residual ||b - J x|| / ||b|| recomputed after GMRES, never on GMRES's own estimate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla

from .assembly import Blocks


class LinearSolveError(RuntimeError):
    pass


@dataclass
class LinearReport:
    method: str
    iterations: int
    residual: float  # true relative residual


class LinearSolver:
    """Chooses direct or AMG-GMRES from options (data), keeps the AMG hierarchy for a step."""

    def __init__(self, method: str = "auto", direct_max_dofs: int = 60000, rtol: float = 1e-9,
                 maxiter: int = 400, restart: int = 80):
        if method not in ("auto", "direct", "amg"):
            raise ValueError(f"solver.linear must be 'auto', 'direct' or 'amg', got {method!r}")
        self.method, self.direct_max_dofs = method, direct_max_dofs
        self.rtol, self.maxiter, self.restart = rtol, maxiter, restart
        self._amg = None

    def choose(self, ndofs: int) -> str:
        if self.method != "auto":
            return self.method
        return "direct" if ndofs <= self.direct_max_dofs else "amg"

    def new_step(self):
        """Forget the preconditioner: a time step starts from a fresh hierarchy, so that a
        restarted run repeats the uninterrupted one exactly."""
        self._amg = None

    def solve(self, J: Blocks, b: np.ndarray) -> tuple[np.ndarray, LinearReport]:
        method = self.choose(2 * J.n)
        if method == "direct":
            x = spla.spsolve(J.full().tocsc(), b, permc_spec="MMD_AT_PLUS_A")  # 2x faster than COLAMD here
            r = np.linalg.norm(b - J.matvec(x)) / max(np.linalg.norm(b), 1e-300)
            if not np.all(np.isfinite(x)):
                raise LinearSolveError("direct solve produced non-finite values (singular Jacobian?)")
            return x, LinearReport("direct", 1, float(r))
        return self._gmres(J, b)

    def _gmres(self, J: Blocks, b: np.ndarray):
        import pyamg

        n = J.n
        if self._amg is None:
            self._amg = [pyamg.ruge_stuben_solver(K.tocsr(), max_coarse=500) for K in (J.hh, J.AA)]
        Mh, MA = self._amg

        def precondition(r):
            zh = Mh.solve(r[:n], maxiter=1, cycle="V", tol=1e-300)
            zA = MA.solve(r[n:] - J.Ah @ zh, maxiter=1, cycle="V", tol=1e-300)
            return np.concatenate([zh, zA])

        A = spla.LinearOperator((2 * n, 2 * n), matvec=J.matvec, dtype=float)
        M = spla.LinearOperator((2 * n, 2 * n), matvec=precondition, dtype=float)
        count = [0]

        def cb(_):
            count[0] += 1

        bnorm = np.linalg.norm(b)
        if bnorm == 0.0:
            return np.zeros_like(b), LinearReport("amg", 0, 0.0)
        x, info = spla.gmres(A, b, M=M, rtol=self.rtol, atol=0.0, restart=self.restart,
                             maxiter=max(1, self.maxiter // self.restart), callback=cb,
                             callback_type="pr_norm")
        r = float(np.linalg.norm(b - J.matvec(x)) / bnorm)
        if not np.isfinite(r) or r > 10.0 * self.rtol:
            self._amg = None  # a stale hierarchy may be the cause; the retry rebuilds it
            raise LinearSolveError(f"GMRES did not converge: true relative residual {r:.2e} after"
                                   f" {count[0]} iterations (rtol {self.rtol:.1e}, info {info})")
        return x, LinearReport("amg", count[0], r)
