"""Direct solves of the line problems: the steady soliton (``steady``) and its stability (``stability``).

Their unknowns are (h, A) at the nodes of a line, plus a few scalars (V, h0). Ordered as
h_0..h_{N-1}, A_0..A_{N-1} the matrices have a bandwidth of N; interleaved, (h_0, A_0, h_1,
A_1, ...), they are banded (bandwidth 5 for P1), bordered by the scalars' dense rows and
columns. SuperLU's column orderings do not find this, and fill L + U far beyond the band.
Here: LAPACK's band LU (gbtrf, gbtrs) when there is no
border, and SuperLU in the interleaved order (no column permutation, threshold pivoting) with
one step of iterative refinement when there is, checked against the true residual.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import lapack

MAX_BAND = 64  # wider than this, SuperLU
PIVOT_THRESHOLD = 0.1  # SuperLU's diagonal pivot threshold: prefers the band's own diagonal
RESIDUAL_TOL = 1e-10  # ||b - M x|| / ||b|| accepted from the bordered solve, else SuperLU with its own ordering


class SingularMatrix(RuntimeError):
    """A zero pivot in the band LU."""


def interleaving(pairs: int, n: int) -> np.ndarray:
    """The permutation (h_0, A_0, h_1, A_1, ..., then the n - 2 pairs scalars) of the unknowns
    (h_0..h_{pairs-1}, A_0..A_{pairs-1}, scalars)."""
    k = np.arange(pairs)
    return np.r_[np.ravel(np.c_[k, pairs + k]), np.arange(2 * pairs, n)]


class BandLU:
    """LU with partial pivoting of a square sparse matrix of small bandwidth (LAPACK gbtrf)."""

    def __init__(self, M):
        c = sp.coo_matrix(M)
        self.n = M.shape[0]
        self.kl, self.ku = int(max(0, (c.row - c.col).max())), int(max(0, (c.col - c.row).max()))
        ab = np.zeros((2 * self.kl + self.ku + 1, self.n))
        np.add.at(ab, (self.kl + self.ku + c.row - c.col, c.col), c.data)
        self.lu, self.piv, info = lapack.dgbtrf(ab, self.kl, self.ku)
        if info > 0:
            raise SingularMatrix(f"zero pivot at row {info - 1} of the band LU")

    def solve(self, b: np.ndarray) -> np.ndarray:
        x, info = lapack.dgbtrs(self.lu, self.kl, self.ku, b, self.piv)
        if info != 0:
            raise ValueError(f"gbtrs: illegal argument {-info}")
        return x


class LineLU:
    """The factorization of a line problem's matrix M (unknowns ordered h, A, scalars), solved
    in the interleaved order; ``solve`` works in the original order."""

    def __init__(self, M, pairs: int):
        self.perm = interleaving(pairs, M.shape[0])
        self.M = M.tocsr()[self.perm][:, self.perm].tocsc()
        c = self.M.tocoo()
        band = int(np.abs(c.row - c.col).max()) if c.nnz else 0
        self.band = band <= MAX_BAND
        if self.band:
            self.lu = BandLU(self.M)
        else:
            try:
                self.lu = spla.splu(self.M, permc_spec="NATURAL", diag_pivot_thresh=PIVOT_THRESHOLD)
            except RuntimeError as exc:
                raise SingularMatrix(str(exc)) from None

    def solve(self, b: np.ndarray) -> np.ndarray:
        bp = b[self.perm]
        x = self.lu.solve(bp)
        if not self.band:  # threshold pivoting: one step of refinement, then the true residual
            x += self.lu.solve(bp - self.M @ x)
        out = np.empty_like(x)
        out[self.perm] = x
        return out


def solve(M, b: np.ndarray, pairs: int) -> np.ndarray:
    """M x = b for a line problem's matrix (``LineLU``); if the residual of the fast route is
    above RESIDUAL_TOL relative, SuperLU with its own ordering (slow, but the answer)."""
    try:
        x = LineLU(M, pairs).solve(b)
        if np.linalg.norm(M @ x - b) <= RESIDUAL_TOL * max(float(np.linalg.norm(b)), 1e-300):
            return x
    except SingularMatrix:
        pass
    return spla.spsolve(sp.csc_matrix(M), b)
