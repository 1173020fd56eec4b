"""Pseudo-arclength continuation of the soliton family (fem_avalanche.arclength)."""
import numpy as np
import pytest

from fem_avalanche.onedim import arclength, branches, soliton
from fem_avalanche.onedim.steady import SolitonProblem
from fem_avalanche.solver import model

PARAMS = model.Parameters(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0)


@pytest.fixture(scope="module")
def small():
    return soliton.find_soliton(PARAMS, 2.285, dx=0.5)  # the small-m member (m = 29.5)


def _residual(sol):
    """|G| of the steady equations at sol, evaluated afresh (phase: sol's own A(0))."""
    prob = SolitonProblem(sol.params, sol.x, float(sol.A[np.argmin(np.abs(sol.x))]))
    G, _ = prob.residual_jacobian(sol.h, sol.A, sol.V, sol.h0, jacobian=False)
    return float(np.linalg.norm(G))


def test_the_path_passes_the_fold_of_h0_where_continuation_in_h0_stops(small):
    """Up in m from the small member: h0 falls to the fold (about 2.07 near m = 60) and rises
    again, every point solves the steady equations, and m keeps increasing. Continuation in h0
    from the same member stops at the fold."""
    pts = []
    for s in arclength.path(small, up=True):
        pts.append(s)
        if s.m > 90:
            break
    m, h0 = np.array([s.m for s in pts]), np.array([s.h0 for s in pts])
    assert np.all(np.diff(m) > 0)
    k = int(np.argmin(h0))
    assert 0 < k < len(pts) - 1 and 2.0 < h0[k] < 2.1 and 40 < m[k] < 75
    assert h0[-1] > h0[k] + 5e-3
    assert max(_residual(s) for s in pts) < 1e-8
    assert branches.branch_of(pts[0])[0] == "small" and branches.branch_of(pts[-1])[0] == "large"
    with pytest.raises(soliton.SolitonError, match="fold"):
        soliton.continue_h0(small, 2.0)


def test_to_mass_lands_on_the_mass_and_agrees_with_newton_at_fixed_mass(small):
    """The arclength route to m = 45 and a short Newton walk at fixed mass (m prescribed,
    natural steps of 2) reach the same soliton."""
    s = arclength.to_mass(small, 45.0)
    assert s.m == pytest.approx(45.0, rel=1e-10)
    walk = small
    for m in np.arange(31.0, 45.1, 2.0):
        walk = soliton.resolve(walk, mass=float(min(m, 45.0)))
    walk = soliton.resolve(walk, mass=45.0)
    assert s.V == pytest.approx(walk.V, rel=1e-9) and s.h0 == pytest.approx(walk.h0, rel=1e-9)
    assert np.max(np.abs(s.h - walk.h)) < 1e-7


@pytest.mark.slow
def test_a_turning_point_of_m_on_a_coarse_line_is_reported_with_the_last_soliton(small):
    """At dx = 0.5 the large branch turns back in m near m = 246 (spurious: the steep front is
    not resolved; at dx = 0.25 the family goes on past 300). It is reported, with the soliton
    before it, and reach refines there and goes on."""
    with pytest.raises(soliton.SolitonError, match="turns back in m") as info:
        soliton.soliton_with_mass(PARAMS, 300.0, start=small, grow=True)
    last = info.value.last
    assert last is not None and 200 < last.m < 260 and _residual(last) < 1e-8
    s = soliton.reach(PARAMS, m=300.0, x_min=None)
    assert s.m == pytest.approx(300.0, rel=1e-9) and np.diff(s.x).max() <= 0.25 + 1e-9
