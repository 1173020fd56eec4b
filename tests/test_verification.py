"""Verification: the manufactured sources, and the observed orders of convergence (issue 6)."""
import dataclasses
import math

import numpy as np
import pytest

from fem_avalanche.solver.model import Parameters
from fem_avalanche.study import verification as V


@pytest.fixture(scope="module", params=[False, True], ids=["periodic", "walled"])
def ms(request):
    return V.manufactured(Parameters(), walled=request.param)


def test_sources_satisfy_the_continuous_equations(ms):
    """h*, A* with the symbolic sources solve the strong form, checked by central differences."""
    rng = np.random.default_rng(0)
    x, y, t = rng.uniform(0, ms.L, (3, 200))
    r_h, r_A = V.strong_residuals(ms, x, y, t, eps=1e-3)
    scale_h, scale_A = np.abs(ms.s_h(x, y, t)).max(), np.abs(ms.s_A(x, y, t)).max()
    assert scale_h > 0.5 and scale_A > 0.5  # the sources are not trivially small
    assert np.abs(r_h).max() < 1e-5 * scale_h and np.abs(r_A).max() < 1e-5 * scale_A
    # the check sees an error in a source: the sources of beta = +2 fail it by O(1)
    wrong = V.manufactured(Parameters(beta=2.0), walled=ms.tilt != 0)
    ms_wrong = dataclasses.replace(ms, s_A=wrong.s_A)
    assert np.abs(V.strong_residuals(ms_wrong, x, y, t)[1]).max() > 0.1 * scale_A


def test_manufactured_solution_is_admissible(ms):
    """h* > 0, A* > 0 everywhere; on the walls the mass flux and dA/dn vanish."""
    g = np.linspace(0, ms.L, 41)
    X, Y, T = np.meshgrid(g, g, np.linspace(0, 1, 11), indexing="ij")
    assert ms.h(X, Y, T).min() > 0.5 and ms.A(X, Y, T).min() > 0.25
    if ms.tilt:
        p = ms.params
        for side in (0.0, ms.L):
            s = np.full_like(g, side)
            for tt in (0.0, 0.3, 1.0):
                # x walls: F_x = alpha h^3 A (1 - h_x / phi) = 0 and A_x = 0; y walls: h_y = A_y = 0
                assert np.allclose(1 - ms.h_x(s, g, tt) / p.phi, 0, atol=1e-12)
                assert np.allclose(ms.A_x(s, g, tt), 0, atol=1e-12)
                assert np.allclose(ms.h_y(g, s, tt), 0, atol=1e-12)
                assert np.allclose(ms.A_y(g, s, tt), 0, atol=1e-12)


def test_observed_orders_and_richardson_on_known_sequences():
    h = np.array([0.4, 0.2, 0.1, 0.05])
    assert np.allclose(V.observed_orders(h, 3 * h**2)[1:], 2.0)
    assert np.allclose(V.observed_orders(h, 0.5 * h)[1:], 1.0)
    p, ext = V.richardson(list(h), list(1.5 + 0.7 * h**2))
    assert math.isclose(p, 2.0, rel_tol=1e-9) and math.isclose(ext, 1.5, rel_tol=1e-12)
    with pytest.raises(V.VerificationError, match="refinement ratio"):
        V.richardson([0.4, 0.2, 0.05], [1.0, 1.1, 1.2])


@pytest.mark.parametrize("kind", V.MMS_MESHES)
def test_space_orders(kind):
    """P1: L2 order 2 and H1 order 1 for h and A on the finest pair, each mesh kind."""
    st = V.space_study(kind, levels=(8, 16, 32, 64))
    for col, p in st.finest_orders().items():
        assert abs(p - st.expected[col]) < 0.15, f"{kind}: {col} order {p:.3f}\n{st.table()}"
    assert max(r["residual"] for r in st.rows) < 1e-8  # every Newton solve converged


def test_time_order_bdf2():
    st = V.time_study(steps=(4, 8, 16, 32), n=16)
    for col, p in st.finest_orders().items():
        assert abs(p - 2.0) < 0.15, f"{col} order {p:.3f}\n{st.table()}"
    # the error against h*, A* stalls at the spatial error of the mesh: the reference is needed
    last = st.rows[-1]
    assert last["exact_L2_h"] > 5 * last["L2_h"]


def test_self_convergence_of_the_soliton_speed():
    rows = V.soliton_speed((0.5, 0.25, 0.125))
    last = rows[-1]
    assert abs(last["order"] - 2.0) < 0.15
    # the extrapolated speed lies beyond the finest value, closer to it than the last difference
    assert abs(last["richardson"] - last["value"]) < abs(last["diff"])


@pytest.mark.slow
def test_self_convergence_of_a_short_2d_run():
    """X_A after a 2D run from a bent soliton converges at about second order (measured 1.81)."""
    rows = V.run_centroid((0.5, 0.25, 0.125))
    last = rows[-1]
    assert 1.6 < last["order"] < 2.4
    assert abs(last["richardson"] - last["value"]) < abs(last["diff"])


def test_the_self_study_says_how_long_it_takes_before_it_starts(monkeypatch, caplog):
    """Minutes of work are announced first: the estimate is reported before the study begins."""
    import logging

    import fem_avalanche as fa
    from fem_avalanche.study import verification

    said = []

    def study():
        said.extend(r.getMessage() for r in caplog.records)
        raise verification.VerificationError("stopped here (the test's)")
    monkeypatch.setattr(verification, "self_study", study)
    with caplog.at_level(logging.INFO, logger="fem_avalanche"), pytest.raises(verification.VerificationError):
        fa.convergence("self")
    assert any("about 3 minutes here" in m for m in said), said
