"""Transverse linear stability of solitons (paper Eqs. 9-15, Fig. 2)."""
import json

import numpy as np
import pytest

from fem_avalanche import cli
from fem_avalanche.onedim import soliton, stability
from fem_avalanche.solver import model

FIG2 = model.Parameters(alpha=0.08, phi=0.5, delta0=1.15, beta=-2.0)  # the paper's Fig. 2, m = 102
M = 102.0


@pytest.fixture(scope="module")
def coarse():
    return soliton.reach(FIG2, m=M, dx=0.5, x_min=-200.0)


@pytest.fixture(scope="module")
def default():
    return soliton.reach(FIG2, m=M, dx=0.25, x_min=-200.0)


def test_transverse_terms_are_the_model_forms_with_d_dy_replaced_by_iq(coarse):
    """Assembled directly at each q, the q-dependent blocks are exactly q^2 times one matrix
    (no term odd in q, nothing at q = 0), and equal (alpha/phi) h^3 A q^2 on each cell (h-rows)
    and q^2 times the lumped mass (A-rows), computed here without the forms."""
    T = stability.TransverseStability(coarse)
    (h0, a0), (h1, a1), (h3, a3) = (T.transverse(q) for q in (0.0, 0.1, 0.3))
    assert abs(h0).max() == 0 and abs(a0).max() < 1e-14
    assert abs(h3 - 9 * h1).max() < 1e-12 * abs(h3).max()
    assert abs(a3 - 9 * a1).max() < 1e-12 * abs(a3).max()
    s, p = coarse, coarse.params
    mid = lambda u: 0.5 * (u[1:] + u[:-1])
    g = (p.alpha / p.phi) * mid(s.h) ** 3 * np.maximum(mid(s.A), 0) * np.diff(s.x)
    np.testing.assert_allclose(h1.toarray().sum(1), 0.01 * g, rtol=1e-12, atol=1e-18)
    lumped = np.r_[np.diff(s.x) / 2, 0] + np.r_[0, np.diff(s.x) / 2]
    np.testing.assert_allclose(a1.diagonal(), 0.01 * lumped, rtol=1e-12)


def test_translation_mode_has_zero_growth_rate(coarse, default):
    """q = 0: lambda = 0 with eigenvector (h_x, A_x); the error falls fast with dx
    (measured: 1.5e-7, 1.1e-8, 4e-12 at dx = 0.5, 0.25, 0.125)."""
    lam, cos = [], []
    for s in (coarse, default):
        T = stability.TransverseStability(s)
        assert T.steady_residual < 1e-9  # the soliton is an exact steady state of this discretization
        g = T.leading(0.0)
        hx, Ax = stability.translation_mode(s)
        v, w = np.r_[hx, Ax], np.r_[g.h, g.A]
        lam.append(abs(g.lam))
        cos.append(abs(np.vdot(v, w)) / (np.linalg.norm(v) * np.linalg.norm(w)))
    assert lam[0] < 1e-6 and lam[1] < 0.2 * lam[0]
    assert cos[0] > 0.98 and cos[1] > 0.995 and cos[1] > cos[0]


def test_shift_invert_finds_the_rightmost_eigenvalue_of_the_dense_spectrum(coarse):
    T = stability.TransverseStability(coarse)
    for q in (0.06, 0.2):
        dense = T.dense_spectrum(q)
        lead = T.leading(q)
        assert lead.lam == pytest.approx(dense[0], abs=1e-9), q


def test_unstable_band_at_the_paper_fig2_parameters(default):
    """delta0 = 1.15, alpha = 0.08, m = 102: lambda > 0 on 0 < q < q_c, < 0 beyond."""
    T = stability.TransverseStability(default)
    qs = np.linspace(0.0, 0.2, 21)
    modes = T.dispersion(qs)
    lam = np.array([m.lam.real for m in modes])
    positive = qs[1:][lam[1:] > 0]
    assert len(positive) and np.all(np.diff(positive) > 0)
    q_c = positive.max()
    assert 0.08 < q_c < 0.16 and np.all(lam[qs > q_c + 1e-12] < 0)
    q_star, lam_star = T.optimum(qs, modes)
    assert 0 < q_star < q_c and lam_star > lam[1:].max() - 1e-12


def test_q_star_and_lambda_star_converge_under_refinement(default):
    """dx = 0.25, 0.125, 0.0625: the changes of q* and lambda* fall by more than 2x a halving,
    and the last is below 0.5% (measured: lambda* = 0.009791, 0.009660, 0.009637; q* within
    0.15%). At dx = 0.25 lambda* is 0.7-1.4% from dx = 0.125, depending on where the shock sits
    between the nodes."""
    levels = [default]
    for _ in range(2):  # halve the spacing, at the mass M
        levels.append(soliton.refine_once(levels[-1], fixed_mass=True))
    qs = np.linspace(0.0, 0.12, 13)
    out = []
    for s in levels:
        T = stability.TransverseStability(s)
        out.append(T.optimum(qs, T.dispersion(qs)))
    (q1, l1), (q2, l2), (q3, l3) = out
    assert abs(q2 / q3 - 1) < 0.005 and abs(l2 / l3 - 1) < 0.005, out
    assert abs(l2 - l3) < 0.5 * abs(l1 - l2), out


def test_small_q_growth_rate_agrees_with_the_reduced_theory(default):
    """Eq. (l0) with zeta1, zeta2, V_m, tau from the family: relative error -25% at q = 0.02,
    shrinking as q -> 0, to about 1% at q = 0.002."""
    T = stability.TransverseStability(default)
    R = stability.reduced_theory(default)
    qs = [0.02, 0.01, 0.005, 0.002]
    err = [R.growth_rate(q) / T.leading(q).lam.real - 1 for q in qs]
    assert np.all(np.diff(np.abs(err)) < 0), err
    assert abs(err[-1]) < 0.03 and 0.15 < abs(err[0]) < 0.35, err
    assert R.criterion > 1  # Eq. (14) says unstable, as the numerics do


def test_reduced_theory_coefficients_computed_another_way(default):
    """zeta1 by a different quadrature (np.gradient, trapezoid) and V_m by family differences."""
    R = stability.reduced_theory(default)
    s, p = default, default.params
    zeta1 = (p.alpha / p.phi) * np.trapezoid(s.A * s.h**3 * np.gradient(s.h, s.x), s.x)
    assert R.zeta1 == pytest.approx(zeta1, rel=0.02)
    fam = [soliton.resolve(s, mass=m) for m in (M - 2.0, M, M + 2.0)]
    assert R.V_m == pytest.approx(soliton.velocity_slope(fam)[1], rel=1e-3)
    assert R.h_m == pytest.approx((fam[2].h0 - fam[0].h0) / 4.0, rel=1e-3)


def test_cli_stability_writes_its_results(tmp_path, capsys):
    out = tmp_path / "st"
    rc = cli.main(["stability", "--alpha", "0.08", "--delta0", "1.15", "--m", "102", "--dx", "0.5",
                   "--q", "0:0.12:7", "--out", str(out)])
    assert rc == 0
    assert "lambda(q): 7/7 wavenumbers" in capsys.readouterr().err  # the sweep over q shows progress
    info = json.loads((out / "stability.json").read_text())
    for key in ("q_star", "lambda_star", "alpha", "delta0", "beta", "phi", "h0", "m", "V", "zeta1", "zeta2",
                "tau", "V_m"):
        assert np.isfinite(info[key]), key
    assert info["lambda_star"] > 0 and info["m"] == pytest.approx(102.0)
    rows = np.loadtxt(out / "dispersion.csv", delimiter=",", skiprows=1)
    assert rows.shape == (7, 4) and rows[0, 0] == 0.0 and abs(rows[0, 1]) < 1e-6
    assert (out / "dispersion.png").stat().st_size > 1000
    assert cli.main(["stability", "--m", "102", "--q", "0:0.12:7", "--out", str(out)]) == 2  # not empty
    assert "not empty" in capsys.readouterr().err


@pytest.mark.parametrize("argv, bad", [
    (["--m", "-3"], "--m"), (["--h0", "2.3", "--q", "0:0.1"], "a:b:n"), (["--h0", "2.3", "--dx", "0"], "--dx"),
    (["--m", "50", "--q=-1:0.1:5"], "--q"), (["--m", "50", "--alpha", "-1"], "alpha"),
    (["--m", "50", "--dx-front", "0.5"], "--dx-front"),
])
def test_cli_stability_refuses_bad_input(tmp_path, capsys, argv, bad):
    assert cli.main(["stability", *argv, "--out", str(tmp_path / "x")]) == 2
    assert bad in capsys.readouterr().err


@pytest.mark.slow
def test_q_star_falls_with_alpha_and_vanishes_at_alpha_c():
    """Fig. 2 inset (delta0 = 1.15, m = 102): q* decreases as alpha decreases, and the long-wave
    coefficient of lambda ~ c q^2 changes sign at alpha_c, below which there is no instability."""
    scan = stability.scan_alpha(FIG2, [0.12, 0.08, 0.05, 0.03, 0.02, 0.01], M, np.linspace(0, 0.16, 17), dx=0.5)
    rows = sorted(scan.rows, key=lambda r: r["alpha"])
    q = [r["q_star"] for r in rows]
    unstable = [r for r in rows if r["q_star"] > 0]
    assert np.all(np.diff([r["q_star"] for r in unstable]) > 0)
    assert q[0] == 0.0 and scan.alpha_c is not None and rows[0]["alpha"] < scan.alpha_c < rows[-1]["alpha"]


def test_a_graded_front_mesh_matches_the_uniform_fine_mesh(default):
    """dx = 0.25 with dx_front = 0.125 near the front gives the soliton and the growth rate of
    the uniform dx = 0.125 mesh (the error is made at the front), on a non-uniform mesh that
    keeps the soliton an exact steady state (translation mode at 0)."""
    guess = (default.x, default.h, default.A, default.V)
    graded = soliton.find_soliton(FIG2, default.h0, dx=0.25, x_min=-200.0, guess=guess, mass=M, dx_front=0.125)
    uniform = soliton.find_soliton(FIG2, default.h0, dx=0.125, x_min=-200.0, guess=guess, mass=M)
    assert len(graded.x) < 0.7 * len(uniform.x) and np.ptp(np.diff(graded.x)) > 0.1
    assert graded.V == pytest.approx(uniform.V, rel=2e-4) and graded.h0 == pytest.approx(uniform.h0, rel=2e-4)
    lam = [stability.TransverseStability(s).leading(0.06).lam.real for s in (default, graded, uniform)]
    assert abs(lam[1] / lam[2] - 1) < 0.25 * abs(lam[0] / lam[2] - 1), lam
    assert abs(stability.TransverseStability(graded).leading(0.0).lam) < 1e-7


@pytest.mark.slow
def test_beta_plus_two_is_unstable_too_once_its_front_is_resolved():
    """The printed-sign soliton (beta = +2) is a shock-like wedge (front ~0.25 wide). With the
    front band refined, lambda(q) converges (dx_front 0.05 -> 0.025: q* within 3%, lambda*
    within 10%) and has a band of instability as well."""
    p = model.Parameters(alpha=0.08, phi=0.5, delta0=1.15, beta=2.0)
    s = soliton.reach(p, m=M, dx=0.25, x_min=-200.0, dx_front=0.05)
    finer = soliton.find_soliton(p, s.h0, dx=0.25, x_min=-200.0, guess=(s.x, s.h, s.A, s.V), mass=M,
                                 dx_front=0.025)
    assert s.h_max > 4 * s.h0 and s.front_width < 0.4
    qs = np.linspace(0.0, 0.2, 21)
    out = []
    for sol in (s, finer):
        T = stability.TransverseStability(sol)
        assert abs(T.leading(0.0).lam) < 1e-5
        modes = T.dispersion(qs)
        assert modes[-1].lam.real < 0
        out.append(T.optimum(qs, modes))
    (q1, l1), (q2, l2) = out
    assert l2 > 0 and 0 < q2 < 0.2
    assert abs(q1 / q2 - 1) < 0.03 and abs(l1 / l2 - 1) < 0.1, out


@pytest.mark.slow
def test_cli_defaults_resolve_the_shock_like_beta_plus_two_soliton(tmp_path, capsys):
    """Issue 18: with defaults, the beta = +2 soliton of docs/stability.md's table (m = 102,
    explicit dx_front = 0.0125: V = 1.04236, q* = 0.0540, lambda* = 0.01831) is reproduced, V to
    1e-3, and its translation eigenvalue is below 1e-6 of the spectrum's scale."""
    out = tmp_path / "bp"
    rc = cli.main(["stability", "--alpha", "0.08", "--delta0", "1.15", "--beta", "2", "--phi", "0.5", "--m", "102",
                   "--q", "0:0.12:13", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    info = json.loads((out / "stability.json").read_text())
    assert info["resolution"] == "automatic" and info["translation_relative"] < 1e-6
    assert info["V"] == pytest.approx(1.04236, rel=1e-3)
    assert info["q_star"] == pytest.approx(0.0540, rel=1e-2) and info["lambda_star"] == pytest.approx(0.01831, rel=2e-2)


@pytest.mark.slow
def test_cli_soliton_at_given_h0_inverts_the_given_mass_for_beta_plus_two(tmp_path, capsys):
    """Issue 18, item 4: at beta = +2 the default dx = 0.25 gave m 7-9% high at given h0. With
    the automatic resolution, the soliton on the deposit of the resolved m = 102 soliton
    (h0 = 1.7863213, the test above's) has m = 102 within 2e-3 and the same V within 1e-3."""
    out = tmp_path / "s"
    rc = cli.main(["soliton", "--alpha", "0.08", "--delta0", "1.15", "--beta", "2", "--phi", "0.5",
                   "--h0", "1.7863213", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    info = json.loads((out / "soliton.json").read_text())
    assert info["m"] == pytest.approx(102.0, rel=2e-3) and info["V"] == pytest.approx(1.04236, rel=1e-3)
