"""The 2D check of the linear theory (growth.py): the moving window and the measured rates."""
import numpy as np
import pytest

from fem_avalanche.config.settings import AdaptSettings, SchemeSettings
from fem_avalanche.meshing.domain import rectangle
from fem_avalanche.onedim import soliton, stability
from fem_avalanche.solver import model
from fem_avalanche.solver.assembly import P1System
from fem_avalanche.study import growth


def test_moving_window_is_a_symmetry_of_the_discretization(rng):
    """F(shift(u, k)) = shift(F(u), k) away from the columns that enter at x_max, for even k on
    the checkerboard strip; an odd k (which would swap the two kinds of node) is refused."""
    dx, dy = 0.5, 0.7
    dom = rectangle(20.0, 8 * dy, dx, dy, diagonals="checker", left="outflow", right="inflow")
    S = P1System(dom, model.Parameters())
    n = S.n
    x = dom.dof_coords[0]
    u_D = np.concatenate([np.full(n, 2.3), np.zeros(n)])
    u = np.concatenate([2.3 + rng.uniform(0, 2, n), rng.uniform(0.1, 1, n)])
    W = growth.MovingWindow(dom, dx, dy, u_D)
    k = 4
    inner = np.flatnonzero(x < 20.0 - (k + 1) * dx)
    inner = inner[x[inner] > 0]  # the outflow column has its own boundary rows
    lhs = S.residual(W.shift(u, k))
    rhs = W.shift(S.residual(u), k)
    for part in (0, 1):
        np.testing.assert_allclose(lhs[part * n + inner], rhs[part * n + inner], rtol=1e-12, atol=1e-12)
    with pytest.raises(growth.GrowthError, match="even"):
        W.shift(u, 3)


def test_growth_rejects_bad_input():
    sol = soliton.Soliton(x=np.linspace(-10, 5, 31), h=np.full(31, 2.3), A=np.zeros(31), V=1.0, h0=2.3,
                          params=model.Parameters(), residual=0.0, newton_residuals=[])
    with pytest.raises(growth.GrowthError, match="q must be > 0, got -0.1"):
        growth.measure(sol, -0.1)
    with pytest.raises(growth.GrowthError, match="start must be"):
        growth.measure(sol, 0.1, start="noise")
    with pytest.raises(growth.GrowthError, match="needs the checkerboard mesh, got diagonals='parallel'"):
        growth.measure(sol, 0.1, half=True, diagonals="parallel")


def test_modulation_decays_below_alpha_c_and_mass_is_exact():
    """alpha = 0.005, far below alpha_c (between 0.01 and 0.02 at delta0 = 1.15, README): a
    stripe whose position is modulated by cos(q y) straightens out in the 2D solver (periodic
    domain, checkerboard mesh), while the total mass stays exact."""
    from fem_avalanche.config.settings import Initial, SolverOptions, TimeOptions
    from fem_avalanche.runner.analysis import FrontTracker
    from fem_avalanche.solver.timestep import BDF2

    q, Lx = 0.1, 60.0
    Ly = 2 * np.pi / q
    dom = rectangle(Lx, Ly, 1.0, Ly / 62, diagonals="checker")
    S = P1System(dom, model.Parameters(alpha=0.005, delta0=1.15))
    x, y = dom.dof_coords
    s = Initial(width=10.0, x_center=15.0).stripe(x - np.cos(q * y), Lx)
    u0 = np.concatenate([2.285 + 2.0 * s, s])
    stepper = BDF2(S, TimeOptions(rtol=1e-3, atol=1e-3, dt_max=1.0), SolverOptions(linear="direct"))
    state = stepper.initial_state(u0)
    tracker = FrontTracker(dom, S.mass, strips=62)
    proj = np.exp(-1j * q * np.arange(62) * Ly / 62) * (2.0 / 62)
    amp = [abs(proj @ tracker.positions(s))]
    for t in range(10, 61, 10):
        state = stepper.advance(state, float(t))
        amp.append(abs(proj @ tracker.positions(state.u[S.n:])))
        assert abs(S.total_mass(state.u) / S.total_mass(u0) - 1) < 1e-10
    assert state.u[S.n:].max() > 0.5  # still an avalanche, not a dying stripe
    assert np.all(np.diff(amp) < 0), amp
    assert amp[-1] < 0.92 * amp[0], amp


@pytest.fixture(scope="module")
def soliton_alpha008():
    p = model.Parameters(alpha=0.08, delta0=1.15)
    sol = soliton.reach(p, m=102.0, dx=0.25, x_min=-200.0)
    return sol, stability.TransverseStability(sol)


@pytest.mark.slow
@pytest.mark.parametrize("q", [0.1, 0.15])
def test_2d_growth_rate_follows_the_linear_theory(soliton_alpha008, q):
    """The 2D solver (square cells, dx = 0.5) on a strip one wavelength wide: the cos(q y) mode
    grows (q = 0.1, inside the band) or decays (q = 0.15, outside) exponentially, stays a pure
    cosine, and its rate has the sign of lambda(q) and is within 30% of it. README: at this dx
    the 2D rate is 6% above lambda at q = 0.06 and 25% at q = 0.1; 5% needs finer meshes."""
    sol, theory = soliton_alpha008
    lam = theory.leading(q).lam.real
    g = growth.measure(sol, q, dx=0.5, x_min=-150.0, x_max=12.0, dt=0.1, t_end=20.0, start="mode",
                       every=0.5, fit_from=0.25)
    assert g.sin_ratio < 1e-8
    assert g.exponential
    assert np.sign(g.rate) == np.sign(lam)
    assert abs(g.rate / lam - 1) < 0.3, (g.rate, lam)


@pytest.mark.slow
@pytest.mark.parametrize("q, t_end", [(0.06, 12.0), (0.07, 20.0), (0.08, 20.0)])
def test_2d_growth_rate_within_5_percent_at_dx_025(soliton_alpha008, q, t_end):
    """Issue 5's target: at dx = 0.25, dt = 0.05 (walled half-strip, 100-140k nodes, 15-25 min
    each) the 2D rate is within 5% of lambda(q) at three q of the unstable band, lambda taken
    on the line mesh dx = 0.125 (converged to 0.7%). Measured: +1.9%, +2.2%, +3.0%."""
    sol, _ = soliton_alpha008
    fine = soliton.reach(sol.params, m=102.0, dx=0.125, x_min=-200.0)
    lam = stability.TransverseStability(fine).leading(q).lam.real
    g = growth.measure(sol, q, dx=0.25, x_min=-150.0, x_max=12.0, dt=0.05, t_end=t_end, start="mode",
                       every=0.5, fit_from=0.25, half=True)
    assert lam > 0 and g.exponential
    assert abs(g.rate / lam - 1) < 0.05, (g.rate, lam)


def test_walled_half_strip_holds_the_cosine_mode_exactly(soliton_alpha008):
    """y = 0 and y = pi/q are mirror lines of the y-periodic checkerboard strip: the walled
    half-strip gives the same amplitude history as the full one, to solver tolerance."""
    sol, _ = soliton_alpha008
    kw = dict(dx=1.0, x_min=-60.0, x_max=10.0, dt=0.2, t_end=2.0, every=0.5, fit_from=0.0, solver="direct")
    full = growth.measure(sol, 0.3, **kw)
    half = growth.measure(sol, 0.3, half=True, **kw)
    assert half.nodes < 0.6 * full.nodes
    np.testing.assert_allclose(half.amplitudes, full.amplitudes, rtol=1e-6)
    assert full.amplitudes[-1] != full.amplitudes[0]  # something happened


def test_the_default_step_keeps_the_front_within_a_quarter_cell_and_a_longer_one_is_warned_of(
        soliton_alpha008, caplog):
    """dt=None: the largest step that divides the sampling interval with |V| dt <= dx / 4 (the
    rate's time error 0.25% or less, docs/accuracy.md) and dt <= 0.1; an explicit longer step
    runs, with a warning that names the cells a step and the step to take."""
    for V, dx, every in ((2.34, 0.5, 0.5), (2.34, 0.5, 2.0), (1.95, 0.25, 0.5), (0.3, 1.0, 2.0), (-2.0, 0.5, 0.7)):
        dt = growth.step_for(V, dx, every)
        n = every / dt
        assert abs(V) * dt <= 0.25 * dx * (1 + 1e-12) and dt <= 0.1 + 1e-15 and abs(n - round(n)) < 1e-9
        assert abs(V) * every / (round(n) - 1) > 0.25 * dx or every / (round(n) - 1) > 0.1  # the largest
    sol, _ = soliton_alpha008
    kw = dict(dx=1.0, x_min=-40.0, x_max=10.0, t_end=1.6, every=0.4, fit_from=0.0, half=True, solver="direct",
              start="mode", scheme=SchemeSettings.lumped())
    notes = {}
    for dt in (0.2, None):
        caplog.clear()
        with caplog.at_level("WARNING", logger="fem_avalanche"):
            g = growth.measure(sol, 0.3, dt=dt, **kw)
        notes[dt] = [r.getMessage() for r in caplog.records if getattr(r, "event", None) == "growth"]
        assert g.steps == round(1.6 / (dt or growth.step_for(sol.V, 1.0, 0.4)))
    assert not notes[None] and len(notes[0.2]) == 1
    assert "0.47 cells a step" in notes[0.2][0] and "take dt <= 0.107" in notes[0.2][0]


@pytest.fixture(scope="module")
def soliton_fig3():
    """The Fig. 3 parameters' soliton with the stripe's mass, m = 40."""
    return soliton.reach(model.Parameters(alpha=0.14, delta0=1.16, beta=-2.0), m=40.0, dx=0.25, x_min=-200.0)


def test_adaptive_growth_rate_equals_the_uniform_one_short(soliton_fig3):
    """Issue 16's check, coarse and brief: the rate of the cos(q y) mode on an adaptive mesh
    (dx 1 at the front, 2 elsewhere; the mesh follows the front) equals the one on the uniform
    dx = 1 mesh (moving window) within 1%, with fewer nodes. The samples are every 0.5 although
    the mesh adapts in between."""
    # the lumped scheme: with the consistent A-mass the two differ by 1-3% at this coarse dx
    # (docs/accuracy.md), a property of the discretization there, not of the adaptive machinery
    kw = dict(x_min=-150.0, x_max=12.0, dt=0.1, t_end=8.0, fit_from=0.25, scheme=SchemeSettings.lumped())
    uni = growth.measure(soliton_fig3, 0.06, dx=1.0, start="mode", half=True, every=0.5, **kw)
    ad = growth.measure_adaptive(soliton_fig3, 0.06, AdaptSettings(enabled=True, dx_min=1.0, dx_max=2.0),
                                 every=0.5, **kw)
    assert ad.nodes < 0.75 * uni.nodes and ad.dx == pytest.approx(1.0, rel=0.01)
    np.testing.assert_allclose(ad.times, 0.5 * np.arange(1, 17), rtol=0, atol=1e-9)
    assert uni.rate > 0 and abs(ad.rate / uni.rate - 1) < 0.01, (ad.rate, uni.rate)


@pytest.fixture(scope="module")
def soliton_fig3_fine():
    """The same soliton on the line mesh dx = 0.125 (as docs/adaptive.md's table)."""
    return soliton.reach(model.Parameters(alpha=0.14, delta0=1.16, beta=-2.0), m=40.0, dx=0.125, x_min=-200.0)


@pytest.mark.slow
@pytest.mark.parametrize("q", [0.06, 0.08])
def test_adaptive_growth_rate_at_dx_025_equals_the_uniform_one(soliton_fig3_fine, q):
    """Issue 16's target: dx_min = 0.25 (dx_max 2) against uniform dx = 0.25, both on the walled
    half-strip, dt = 0.05, t = 12 (3-4 min each): within 1%, with at most 1/4 of the nodes, for
    the front-only criteria (grad_h 0.1, grad_A 0.05; measured +0.71% and +0.99% with 15% of the
    nodes); the default criteria, which refine the body too, within 0.1% (measured -0.01% and
    -0.03% with 36%), from the soliton of the line mesh at dx = 0.125; each one exponential (an
    adaptation can kick the mode: docs/adaptive.md). (From dx = 0.25 the default criteria gave
    -1.3% and -0.6%: a transient of the less exact start.)"""
    sol = soliton_fig3_fine
    kw = dict(x_min=-150.0, x_max=12.0, dt=0.05, t_end=12.0)
    uni = growth.measure(sol, q, dx=0.25, start="mode", half=True, **kw)
    front = AdaptSettings(enabled=True, dx_min=0.25, dx_max=2.0, grad_h=0.1, grad_A=0.05)
    ad = growth.measure_adaptive(sol, q, front, **kw)
    assert ad.nodes <= 0.25 * uni.nodes and ad.exponential and uni.exponential
    assert abs(ad.rate / uni.rate - 1) < 0.01, (ad.rate, uni.rate)
    full = growth.measure_adaptive(sol, q, AdaptSettings(enabled=True, dx_min=0.25, dx_max=2.0), **kw)
    assert full.nodes < 0.4 * uni.nodes and full.exponential
    assert abs(full.rate / uni.rate - 1) < 1e-3, (full.rate, uni.rate)


def test_the_growth_rate_follows_the_scheme():
    """growth.measure takes the 2D scheme: the lumped scheme measures a rate of the same sign as the
    default (q = 0.15 decays, outside the unstable band), from another discretization."""
    from fem_avalanche.config.settings import SchemeSettings

    # dx = 0.5: at dx = 1 the default rules grow this mode (+0.11; SchemeSettings.warn_if_coarse)
    kw = dict(dx=0.5, x_min=-60.0, x_max=12.0, dt=0.2, t_end=4.0, start="mode", every=0.5, fit_from=0.25, half=True)
    rates = {}
    for name, scheme in (("lumped", SchemeSettings.lumped()), ("default", SchemeSettings())):
        sol = soliton.reach(model.Parameters(alpha=0.08, delta0=1.15), m=102.0, dx=0.5, x_min=-200.0, scheme=scheme)
        rates[name] = growth.measure(sol, 0.15, scheme=scheme, **kw)
    lumped, gauss = rates["lumped"], rates["default"]
    assert lumped.rate < 0 and gauss.rate < 0 and gauss.rate != lumped.rate
