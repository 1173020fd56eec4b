"""AMG-preconditioned GMRES solves the Newton system to the requested true residual."""
import numpy as np
import pytest

from fem_avalanche.runner.simulation import Simulation
from fem_avalanche.solver.linalg import LinearSolveError, LinearSolver

from conftest import small_config


@pytest.fixture(scope="module")
def newton_system():
    cfg = small_config(mesh=dict(Lx=60.0, Ly=20.0, dx=0.5), initial=dict(x_center=20.0, noise=0.05))
    sim = Simulation(cfg)
    st = sim.stepper
    state = st.initial_state(sim.initial(sim.domain))
    for _ in range(3):
        state, _ = st.step(state, 0.05)
    a0, hist = st.history(state, 0.05)
    R, J = st.residual(state.u, hist, a0, 0.05)
    return J, -R


def test_amg_gmres_agrees_with_direct_solve(newton_system):
    J, b = newton_system
    x_d, rep_d = LinearSolver("direct").solve(J, b)
    x_a, rep_a = LinearSolver("amg", rtol=1e-10).solve(J, b)
    assert rep_a.residual <= 1e-9 and rep_d.residual < 1e-12
    assert 0 < rep_a.iterations < 100
    assert np.abs(x_a - x_d).max() <= 1e-7 * np.abs(x_d).max()


def test_unconverged_krylov_solve_is_an_error(newton_system):
    J, b = newton_system
    with pytest.raises(LinearSolveError, match="true relative residual"):
        LinearSolver("amg", rtol=1e-14, maxiter=2, restart=2).solve(J, b)


def test_direct_solve_is_independent_of_the_node_numbering(newton_system):
    """The direct solver renumbers (reverse Cuthill-McKee) before SuperLU; a shuffled numbering
    of the same system gives the same solution, permuted."""
    import scipy.sparse as sp

    from fem_avalanche.solver.assembly import Blocks

    J, b = newton_system
    n = J.n
    perm = np.random.default_rng(3).permutation(n)
    P = sp.eye(n, format="csr")[perm]
    Jp = Blocks(*((P @ K @ P.T).tocsr() for K in (J.hh, J.hA, J.Ah, J.AA)))
    bp = np.concatenate([b[:n][perm], b[n:][perm]])
    x, rep = LinearSolver("direct").solve(J, b)
    xp, rep_p = LinearSolver("direct").solve(Jp, bp)
    assert rep.residual < 1e-12 and rep_p.residual < 1e-12
    assert np.allclose(xp, np.concatenate([x[:n][perm], x[n:][perm]]), rtol=0, atol=1e-10 * np.abs(x).max())


def test_direct_solve_on_a_changed_system_and_on_blocks_of_different_patterns(newton_system):
    """The direct solver gathers the values of the shared-pattern blocks into its renumbered matrix
    (found once per pattern). Against scipy's spsolve of the stacked matrix: for the system, for
    new values on the same pattern (a second solve with the same solver), and for blocks whose
    patterns differ (an explicit zero dropped), which take the stacking route."""
    import scipy.sparse.linalg as spla

    from fem_avalanche.solver.assembly import Blocks

    J, b = newton_system
    solver = LinearSolver("direct")
    AA = J.AA.copy()
    AA.data *= np.linspace(1.0, 2.0, AA.nnz)  # the same pattern, new values
    scaled = Blocks(J.hh, 2.0 * J.hA, J.Ah, AA)
    Ah = J.Ah.copy()
    Ah.data[np.flatnonzero(Ah.data)[:5]] = 0.0
    Ah.eliminate_zeros()
    pruned = Blocks(J.hh, J.hA, Ah, J.AA)
    for system in (J, scaled, pruned):
        x, rep = solver.solve(system, b)
        ref = spla.spsolve(system.full().tocsc(), b)
        assert rep.residual < 1e-12
        assert np.abs(x - ref).max() <= 1e-10 * np.abs(ref).max()


def test_amg_gmres_agrees_with_direct_with_one_or_two_sweeps_on_J_AA(newton_system, monkeypatch):
    """J_AA's symmetric Gauss-Seidel takes two sweeps above SGS_TWO_SWEEPS_RHO; either way the
    solve meets its true residual and agrees with the direct one, and two sweeps leave a
    smaller residual of J_AA than one."""
    from fem_avalanche.solver import linalg as la

    J, b = newton_system
    x_d, _ = LinearSolver("direct").solve(J, b)
    left = {}
    for above in (0.0, 1.0):  # every rho lies above 0 (two sweeps), none above 1 (one)
        monkeypatch.setattr(la, "SGS_TWO_SWEEPS_RHO", above)
        s = LinearSolver("amg", rtol=1e-10)
        x_a, rep = s.solve(J, b)
        assert isinstance(s.A_preconditioner, la.SymmetricGaussSeidel)
        r = b[J.n:]
        left[s.A_preconditioner.sweeps] = np.linalg.norm(r - J.AA @ (s.A_preconditioner @ r)) / np.linalg.norm(r)
        assert rep.residual <= 1e-9
        assert np.abs(x_a - x_d).max() <= 1e-7 * np.abs(x_d).max()
    assert set(left) == {1, 2} and left[2] < 0.5 * left[1]
