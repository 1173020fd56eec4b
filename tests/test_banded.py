"""Direct solves of the line problems (fem_avalanche.banded) against SuperLU's own."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fem_avalanche.onedim import banded, soliton
from fem_avalanche.onedim.stability import TransverseStability
from fem_avalanche.solver import model


@pytest.fixture(scope="module")
def sol():
    return soliton.find_soliton(model.Parameters(), 2.285, dx=0.5)


def test_the_bordered_steady_jacobian_is_solved_as_superlu_solves_it(sol):
    """Newton's matrix at given mass: (h, A) blocks bordered by the V and h0 columns and the
    phase and mass rows. The interleaved solve agrees with spsolve to round-off."""
    prob = soliton.SolitonProblem(sol.params, sol.x, float(sol.A[np.argmin(np.abs(sol.x))]))
    z = np.concatenate([sol.h, sol.A, [sol.V, sol.h0]])
    _, J = prob.system(z, sol.m)
    b = np.random.default_rng(0).standard_normal(J.shape[0])
    x = banded.solve(J, b, prob.N)
    ref = spla.spsolve(J.tocsc(), b)
    assert np.linalg.norm(J @ x - b) < 1e-10 * np.linalg.norm(b)
    assert np.abs(x - ref).max() < 1e-8 * np.abs(ref).max()
    assert not banded.LineLU(J, prob.N).band  # bordered: SuperLU in the interleaved order


def test_the_stability_matrix_is_banded_once_interleaved(sol):
    T = TransverseStability(sol)
    L, B = T.matrices(0.06)
    M = (L - 0.05 * B).tocsc()
    lu = banded.LineLU(M, T.N)
    assert lu.band and lu.lu.kl <= 5 and lu.lu.ku <= 5
    b = np.random.default_rng(1).standard_normal(M.shape[0])
    x = lu.solve(b)
    assert np.abs(x - spla.spsolve(M, b)).max() < 1e-10 * np.abs(x).max()


def test_a_singular_band_matrix_is_refused():
    M = sp.diags([[1.0, 2.0, 0.0, 4.0]], [0]).tocsc()
    with pytest.raises(banded.SingularMatrix):
        banded.BandLU(M)
