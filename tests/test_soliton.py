"""Travelling solitons of the steady co-moving problem (paper Eqs. 7-8)."""
import json
import os

import numpy as np
import pytest

from fem_avalanche.config.settings import SolverOptions, TimeOptions
from fem_avalanche.meshing import domain as mesh
from fem_avalanche.onedim import soliton
from fem_avalanche.solver import model
from fem_avalanche.solver.assembly import P1System
from fem_avalanche.solver.timestep import BDF2

PARAMS = model.Parameters(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0)
H0 = 2.285


@pytest.fixture(scope="module")
def base():
    return soliton.find_soliton(PARAMS, H0, dx=0.5)  # from scratch: relaxation, then Newton


def _refine(sol, dx, h0=H0):
    return soliton.find_soliton(PARAMS, h0, dx=dx, guess=(sol.x, sol.h, sol.A, sol.V))


def test_newton_converges_to_a_localized_soliton(base):
    s = _refine(base, 0.25)
    assert s.residual < 1e-9
    r = np.array(s.newton_residuals)
    assert r[-1] < 1e-8 * r[0] or len(r) <= 2
    assert s.V > 0 and s.m > 0 and s.h_max > H0
    assert abs(s.h_minus - H0) < 1e-6  # h returns to h0 behind: a true soliton
    assert s.A[0] < 1e-4 * s.A.max() and abs(s.A[-1]) < 1e-14


def test_mesh_convergence_of_V_and_m(base):
    s = {dx: _refine(base, dx) for dx in (0.5, 0.25, 0.125)}
    for q in ("V", "m"):
        a, b, c = (getattr(s[dx], q) for dx in (0.5, 0.25, 0.125))
        assert abs(b / c - 1) < 0.005, (q, a, b, c)  # the default dx = 0.25 is within 0.5% of dx/2
        order = np.log2(abs(a - b) / abs(b - c))
        assert 1.7 < order < 2.3, (q, order)


def test_mass_balance_V_m_equals_the_integrated_flux(base):
    """V m = int alpha h^3 A (1 - h_x/phi) dx, the flux evaluated here with numpy on the cells."""
    s = _refine(base, 0.25)
    x, h, A = s.x, s.h, s.A
    hm, Am, hx = 0.5 * (h[1:] + h[:-1]), 0.5 * (A[1:] + A[:-1]), np.diff(h) / np.diff(x)
    flux = PARAMS.alpha * hm**3 * np.maximum(Am, 0) * (1 - hx / PARAMS.phi)
    assert s.V * s.m == pytest.approx(np.sum(flux * np.diff(x)), rel=1e-9)


def test_V_increases_with_trapped_mass_along_the_family(base):
    fam = soliton.family(base, [2.1, 2.2, 2.3, 2.35])
    assert [round(s.h0, 12) for s in fam] == [2.1, 2.2, H0, 2.3, 2.35]
    m = np.array([s.m for s in fam])
    V = np.array([s.V for s in fam])
    order = np.argsort(m)
    assert np.all(np.diff(V[order]) > 0), (m, V)


def test_continuation_in_mass_passes_the_fold_of_h0(base):
    """h0(m) has a minimum (a fold): below it no soliton exists, and continuation in h0 stops
    there, while continuation in m (h0 free) goes through; V keeps rising with m."""
    fam = [soliton.soliton_with_mass(PARAMS, m, start=base) for m in (40.0, 60.0, 80.0)]
    h0 = [s.h0 for s in fam]
    assert h0[1] < h0[0] and h0[1] < h0[2], h0
    assert fam[0].V < fam[1].V < fam[2].V
    assert [s.m for s in fam] == pytest.approx([40.0, 60.0, 80.0], rel=1e-9)


def test_parameter_continuation_agrees_with_a_direct_solve(base):
    """Reaching alpha = 0.13 by homotopy at fixed m gives the soliton found directly
    at those parameters (relaxation there, then continuation in m)."""
    target = model.Parameters(alpha=0.13, phi=0.5, delta0=1.16, beta=-2.0)
    s = soliton.soliton_with_mass(PARAMS, 45.0, start=base)
    via = soliton.continue_parameters(s, target)
    direct = soliton.soliton_with_mass(target, 45.0, h0_guess=H0, dx=0.5)
    assert via.params == target
    # the two differ only by where the phase condition pins the profile on the grid, an O(dx^2)
    # effect (1e-5 here); the parameter change itself moves V by 0.6%, h0 by more
    assert via.V == pytest.approx(direct.V, rel=1e-4) and via.h0 == pytest.approx(direct.h0, rel=1e-4)
    assert abs(via.V / s.V - 1) > 0.003


def test_prescribed_mass_recovers_the_same_soliton(base):
    s = _refine(base, 0.25)
    t = soliton.resolve(s, h0=H0 + 0.02, mass=s.m, guess=(s.h + 0.01, s.A, s.V * 1.02))
    assert t.h0 == pytest.approx(H0, rel=1e-8) and t.V == pytest.approx(s.V, rel=1e-8)


def test_soliton_is_a_steady_state_of_the_time_stepper(base):
    """Laid on a quasi-1D periodic strip of the 2D solver, it travels at V and keeps its shape."""
    s = _refine(base, 0.25)
    L = s.x[-1] - s.x[0]
    dom = mesh.rectangle(L, 0.25, 0.25)
    S = P1System(dom, PARAMS)
    x = dom.dof_coords[0] + s.x[0]
    u0 = np.concatenate([np.interp(x, s.x, s.h), np.interp(x, s.x, s.A)])
    st = BDF2(S, TimeOptions(rtol=1e-4, atol=1e-4, dt_init=1e-3), SolverOptions(linear="direct"))
    T = 10.0
    state = st.advance(st.initial_state(u0), T)
    k = 2 * np.pi / L

    def centroid(A):
        return np.angle(np.sum(S.mass * A * np.exp(1j * k * x))) / k
    shift = np.mod(centroid(state.u[S.n:]) - centroid(u0[S.n:]) + L / 2, L) - L / 2
    assert shift / T == pytest.approx(s.V, rel=0.01)
    h_moved = np.interp(np.mod(x - shift - s.x[0], L) + s.x[0], s.x, s.h)
    assert np.abs(state.u[:S.n] - h_moved).max() < 0.02 * (s.h_max - H0)


def test_no_soliton_on_a_too_thin_deposit(base):
    with pytest.raises(soliton.SolitonError):
        _refine(base, 0.5, h0=1.2)


def test_V_m_agrees_with_a_finite_difference_of_two_close_solitons(base):
    fam = [soliton.soliton_with_mass(PARAMS, m, start=base) for m in (34.0, 36.0, 38.0)]
    V_m = soliton.velocity_slope(fam)
    close = [soliton.soliton_with_mass(PARAMS, m, start=fam[1]) for m in (35.99, 36.01)]
    assert V_m[1] == pytest.approx((close[1].V - close[0].V) / 0.02, rel=1e-2)


@pytest.mark.slow
def test_fig1_shapes_shock_like_at_large_alpha_flatter_at_small_alpha():
    """Paper: alpha = 0.08 is shock-like (h_max several h0), alpha = 0.025 nearly rectangular.
    With beta = -2 we get h_max = 2.5 h0 and (h_max - h0)/h0 = 0.45 (README table)."""
    start = soliton.soliton_with_mass(PARAMS, 60.0, dx=0.5, x_min=-300.0)
    big = soliton.continue_parameters(start, model.Parameters(alpha=0.08, phi=0.5, delta0=1.0, beta=-2.0))
    big = soliton.soliton_with_mass(big.params, 147.7, start=big)
    small = soliton.continue_parameters(start, model.Parameters(alpha=0.025, phi=0.5, delta0=1.15, beta=-2.0))
    small = soliton.soliton_with_mass(small.params, 62.0, start=small)
    assert big.h_max > 2.0 * big.h0
    assert (small.h_max - small.h0) / small.h0 < 0.6
    assert big.V == pytest.approx(2.72, rel=0.05) and small.V == pytest.approx(0.86, rel=0.05)


def test_co_moving_relaxation_holds_a_stable_soliton_in_place(base):
    """The relaxation's frame controller keeps the front of a large-m (stable) soliton at x = 0
    and settles on its speed; the upwinded frame term (V dx/2 u_xx, a first guess only) makes
    the relaxed V 2% fast at dx = 0.5. Mass selection is slow: m moves by < 1% in 60 units."""
    s = soliton.soliton_with_mass(PARAMS, 100.0, start=base)
    log = []
    soliton.relax(PARAMS, s.h0, dx=0.5, t_relax=60.0, start=s, log=log)
    t, xf, V, m, h_behind = log[-1]
    assert abs(xf) < 0.2 and abs(log[-2][1]) < 0.2
    assert V == pytest.approx(s.V, rel=0.03)
    assert m == pytest.approx(100.0, rel=0.01)


@pytest.mark.parametrize("params, h0, why", [
    (PARAMS, 1.5, "died"),
    (model.Parameters(alpha=0.14, phi=0.5, delta0=1.5, beta=-2.0), H0, "stays fluidized"),
])
def test_relaxation_fails_loudly_when_there_is_no_soliton(params, h0, why):
    with pytest.raises(soliton.SolitonError, match=why):
        soliton.relax(params, h0, t_relax=80.0)


def _cli(argv, capsys):
    from fem_avalanche import cli
    code = cli.main(argv)
    return code, capsys.readouterr()


@pytest.mark.slow
def test_cli_reaches_the_fig1_point_with_defaults_and_fits_the_tail(tmp_path, capsys):
    """Issue 18: m = 147.7 at the Fig. 1 parameters, with defaults: the line grows until the tail
    fits, the spacing is refined until V, h0 and h_max change by < 1e-3, each stage is reported,
    and V agrees within 1e-3 with a run at an explicit finer spacing (dx 0.03125 on [-300, 30]).
    docs/solitons.md's table has V = 2.828 at dx = 0.25: 0.5% below the converged value."""
    fig1 = ["--alpha", "0.08", "--delta0", "1.0", "--beta", "-2", "--phi", "0.5", "--m", "147.7"]
    out = str(tmp_path / "s")
    code, io = _cli(["soliton", *fig1, "--out", out], capsys)
    assert code == 0, io.err
    assert "lengthening the line" in io.err and "route 2" in io.err and "level 3" in io.err  # progress: stderr
    data = json.load(open(os.path.join(out, "soliton.json")))
    assert data["resolution"] == "automatic" and max(data["error_estimate"].values()) < 1e-3
    assert data["m"] == pytest.approx(147.7, rel=1e-9)
    assert data["tail"] <= soliton.TAIL_TOL and data["x_min"] < -120.0
    code, io = _cli(["soliton", *fig1, "--dx", "0.03125", "--x-min", "-300", "--out", str(tmp_path / "f")], capsys)
    assert code == 0, io.err
    fine = json.load(open(os.path.join(tmp_path, "f", "soliton.json")))
    assert data["V"] == pytest.approx(fine["V"], rel=1e-3) and data["V"] == pytest.approx(2.828, rel=0.01)


@pytest.mark.parametrize("resolution", [pytest.param([], marks=pytest.mark.slow), ["--dx", "0.25"]])
def test_cli_stability_of_the_fig3_soliton_m116(tmp_path, capsys, resolution):
    """Issue 18, item 2: the m = 116 soliton at the Fig. 3 parameters (mesh sequencing from
    dx = 0.5 fails there: its front is steep) is reached by continuation on the fine mesh. The
    translation eigenvalue, 0 for the exact soliton, gauges the discretization: with the
    automatic resolution (the front band widened over the shock) it is below 1e-6 of the
    spectrum's scale; at the explicit dx = 0.25 it is larger (7e-4: the shock is 2-3 cells
    wide) and the command warns, without refining (docs/solitons.md)."""
    out = str(tmp_path / "st")
    code, io = _cli(["stability", "--alpha", "0.14", "--delta0", "1.16", "--beta", "-2", "--phi", "0.5",
                     "--m", "116", "--q", "0:0.084:7", *resolution, "--out", out], capsys)
    assert code == 0, io.err
    data = json.load(open(os.path.join(out, "stability.json")))
    assert data["q_star"] > 0.03 and data["m"] == pytest.approx(116.0, rel=1e-9)
    if not resolution:
        assert data["translation_relative"] < 1e-6 and data["translation_check"] == "passed"
        assert data["q_star"] == pytest.approx(0.0649, rel=1e-2)
    else:
        assert 1e-6 < data["translation_relative"] < 2e-3 and data["translation_check"].startswith("not refined")
        assert "warning: the translation eigenvalue" in io.err


def test_lengthened_keeps_the_soliton_and_fits_its_tail():
    short = soliton.reach(PARAMS, m=40.0, dx=0.5, x_min=-80.0)
    assert soliton.tail(short) > soliton.TAIL_TOL
    long = soliton.lengthened(short)
    assert soliton.tail(long) <= soliton.TAIL_TOL and long.x[0] < short.x[0]
    assert long.m == pytest.approx(40.0, rel=1e-9) and abs(long.V / short.V - 1) < 1e-3


def test_lengthened_grows_the_line_ahead_when_the_toe_reaches_its_end(base):
    """On a line ending 10 ahead of the phase point the last 10 grains hold the front: the line
    grows ahead until A there is below the tolerance, and the soliton (same mass) is the one of
    the default line (V to 1e-6)."""
    x = soliton.line_mesh(-120.0, 10.0, 0.5)
    h = np.interp(x, base.x, base.h)
    A = np.interp(x, base.x, base.A)
    short = soliton.SolitonProblem(PARAMS, x, float(base.A[np.argmin(np.abs(base.x))])).solve(
        h, A, base.V, base.h0, mass=base.m)
    assert soliton.ahead(short) > 1e-3
    long = soliton.lengthened(short)
    assert soliton.ahead(long) <= soliton.TAIL_TOL and long.x[-1] > 10.0 and long.x[0] == short.x[0]
    assert long.m == pytest.approx(base.m, rel=1e-9) and long.V == pytest.approx(base.V, rel=1e-6)


def test_a_family_by_mass_lands_on_each_mass_and_speeds_up_with_it(tmp_path, capsys):
    """soliton-family --m-range (fa.soliton_family(ms=...)): the paper's Fig. 1 parameters, no
    h0 needed; every member has its mass, and V grows with m, as in the paper's Fig. 1."""
    import fem_avalanche as fa
    from fem_avalanche.cli import main

    params = model.Parameters(alpha=0.08, phi=0.5, delta0=1.0, beta=-2.0)
    ms = [100.0, 130.0, 160.0]
    rep = fa.soliton_family(params, ms=ms, dx=0.5)
    assert not rep.missing
    np.testing.assert_allclose([s.m for s in rep.solitons], ms, rtol=1e-8)
    assert np.all(np.diff([s.V for s in rep.solitons]) > 0) and np.all(rep.V_m > 0)
    out = str(tmp_path / "fam")
    assert main(["soliton-family", "--alpha", "0.08", "--delta0", "1", "--m-range", "100:160:3", "--dx", "0.5",
                 "--out", out]) == 0
    rows = open(os.path.join(out, "family.csv")).read().splitlines()
    assert len(rows) == 4
    with pytest.raises(SystemExit):  # argparse: one of --h0-range and --m-range
        main(["soliton-family", "--h0-range", "2:2.3:3", "--m-range", "100:160:3", "--out", out])
