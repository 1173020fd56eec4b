"""The line problems (soliton, lambda(q)) with the 2D scheme's rules ([scheme])."""
from dataclasses import replace

import numpy as np
import pytest

from fem_avalanche.config.settings import SchemeSettings
from fem_avalanche.onedim import soliton, stability, steady
from fem_avalanche.onedim.line_tools import soliton as soliton_task
from fem_avalanche.solver import model

PARAMS = model.Parameters(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0)
H0 = 2.285
LUMPED = SchemeSettings.lumped()
SCHEMES = {
    "lumped": LUMPED,
    "consistent": replace(LUMPED, mass_h="consistent", mass_A="consistent"),
    "gauss_reaction": replace(LUMPED, reaction="gauss", mass_h="consistent", mass_A="consistent"),
    "gauss_all": SchemeSettings(),  # the default
}


@pytest.fixture(scope="module")
def base():
    return soliton.find_soliton(PARAMS, H0, dx=0.5)


def _on(base, scheme, dx):
    """The soliton of ``base``'s h0 with ``scheme``'s rules, on spacing dx."""
    return soliton.find_soliton(PARAMS, H0, dx=dx, guess=(base.x, base.h, base.A, base.V), scheme=scheme)


@pytest.mark.parametrize("name", SCHEMES)
def test_the_line_jacobian_is_the_residual_s_derivative(base, name):
    sol = _on(base, SCHEMES[name], 0.5)
    assert sol.scheme == SCHEMES[name] and sol.residual < 1e-9
    prob = soliton.problem_for(sol)
    rng = np.random.default_rng(0)
    z = np.concatenate([sol.h, sol.A, [sol.V, sol.h0]])
    dz = rng.standard_normal(len(z)) * np.r_[np.full(2 * len(sol.x), 1e-2), 1e-2, 1e-2]
    dz[len(sol.x):2 * len(sol.x)] *= sol.A > 0.05  # away from the kink of A+ at A = 0
    _, J = prob.residual_jacobian(sol.h, sol.A, sol.V, sol.h0)
    eps = 1e-6
    N = len(sol.x)

    def G(w):
        return prob.residual_jacobian(w[:N], w[N:2 * N], w[-2], w[-1], jacobian=False)[0]
    fd = (G(z + eps * dz) - G(z - eps * dz)) / (2 * eps)
    assert np.abs(J @ dz - fd).max() < 1e-6 * np.abs(fd).max()


def test_the_p2_line_jacobian_is_the_residual_s_derivative_and_its_mass_exact(base):
    sol = steady.on_p2(base, 1.0)
    assert sol.residual < 1e-9 and len(sol.x) == 2 * round((base.x[-1] - base.x[0]) / 1.0) + 1
    prob = soliton.problem_for(sol)
    assert prob.degree == 2
    # int phi_i dx of P2: the trapped mass of a quadratic is exact
    q = 1.0 + 0.1 * sol.x + 0.01 * sol.x**2
    a, b = sol.x[0], sol.x[-1]
    assert prob.mass @ q == pytest.approx((b - a) + 0.05 * (b**2 - a**2) + 0.01 / 3 * (b**3 - a**3), rel=1e-13)
    rng = np.random.default_rng(0)
    N = len(sol.x)
    z = np.concatenate([sol.h, sol.A, [sol.V, sol.h0]])
    dz = rng.standard_normal(len(z)) * 1e-2
    dz[N:2 * N] *= sol.A > 0.05
    _, J = prob.residual_jacobian(sol.h, sol.A, sol.V, sol.h0)

    def G(w):
        return prob.residual_jacobian(w[:N], w[N:2 * N], w[-2], w[-1], jacobian=False)[0]
    fd = (G(z + 1e-6 * dz) - G(z - 1e-6 * dz)) / 2e-6
    assert np.abs(J @ dz - fd).max() < 1e-6 * np.abs(fd).max()
    with pytest.raises(ValueError, match="P2"):
        stability.TransverseStability(sol)


def test_p2_converges_faster_to_the_p1_lines_extrapolated_speed(base):
    """The P2 reference (skfem.asm) against the 2D default's P1 rules on the line: V by P2 agrees
    with P1's Richardson extrapolation, at a higher observed order, and at the same unknowns P2's
    V is several times closer."""
    p1 = [_on(base, SCHEMES["gauss_all"], dx).V for dx in (0.25, 0.125, 0.0625)]
    p2 = [steady.on_p2(base, dx).V for dx in (1.0, 0.5, 0.25)]
    order = np.log2((p1[0] - p1[1]) / (p1[1] - p1[2]))
    assert 1.8 < order < 2.3
    limit = p1[2] + (p1[2] - p1[1]) / (2**order - 1)
    e = np.abs(np.array(p2) - limit)  # P2's error changes sign from 1 to 0.5: its order from |e|
    assert np.log2(e[0] / e[1]) > 2.5 and e[2] < 5e-7 * limit
    assert e[1] < abs(p1[0] - limit) / 5  # 601 unknowns each


@pytest.mark.parametrize("name", ["consistent", "gauss_all"])
def test_the_consistent_h_mass_keeps_the_deposit_ahead_exactly_at_h0(base, name):
    sol = _on(base, SCHEMES[name], 0.5)
    assert np.all(sol.h[sol.x > 15] == pytest.approx(H0, abs=1e-12))
    assert sol.A[-1] == 0.0


LARGE = model.Parameters(alpha=0.08, delta0=1.15)  # the soliton of docs/stability.md, m = 102


@pytest.fixture(scope="module")
def large():
    """{(scheme name, dx): the soliton of mass 102 on a uniform line of spacing dx}."""
    return {(n, dx): soliton.reach(LARGE, m=102.0, dx=dx, x_min=-200.0, scheme=SCHEMES[n])
            for n in ("lumped", "gauss_reaction", "gauss_all") for dx in (1.0, 0.5, 0.25)} | {
        ("lumped", 0.125): soliton.reach(LARGE, m=102.0, dx=0.125, x_min=-200.0)}  # the line's default


def test_every_scheme_converges_to_one_soliton_and_the_gauss_rules_faster(large):
    """V: the lumped scheme's Richardson extrapolation from dx = 0.5, 0.25, 0.125 is the limit the
    Gauss rules with consistent mass reach on a line two to four times coarser."""
    a, b, c = (large["lumped", dx].V for dx in (0.5, 0.25, 0.125))
    p = np.log2((a - b) / (b - c))
    assert 1.7 < p < 2.5
    limit = c + (c - b) / (2**p - 1)
    err = {k: abs(s.V / limit - 1) for k, s in large.items()}
    assert err["lumped", 0.5] > 5e-3  # the error the rules are there for
    for n in ("gauss_reaction", "gauss_all"):
        assert err[n, 0.5] < err["lumped", 0.25] and err[n, 1.0] < err["lumped", 0.5], (n, err)
        assert err[n, 0.25] < 3e-4, (n, err)


@pytest.mark.parametrize("name", ["lumped", "gauss_reaction", "gauss_all"])
def test_the_translation_eigenvalue_falls_with_the_spacing_for_every_scheme(large, name):
    lam0 = []
    for dx in (0.5, 0.25):
        sol = large[name, dx]
        trans, _, _ = stability.zero_modes(stability.TransverseStability(sol), sol)
        lam0.append(abs(trans.lam))
    assert lam0[1] < 0.25 * lam0[0] and lam0[1] < 2e-4, lam0


def test_the_stability_problem_takes_the_soliton_s_a_mass(base):
    sol = _on(base, SCHEMES["gauss_all"], 0.5)
    T = stability.TransverseStability(sol)
    _, B = T.matrices(0.0)
    n = T.N
    M = soliton.problem_for(sol).M_A
    assert M.nnz == 3 * len(sol.x) - 2  # consistent: tridiagonal
    assert abs(B[n:, n:] - M[:n, :n]).max() == 0.0


def test_the_soliton_report_names_its_scheme():
    rep = soliton_task(PARAMS, m=60.0, dx=0.5, scheme=SCHEMES["gauss_all"])
    assert rep.record()["scheme"] == dict(mass_h="consistent", mass_A="consistent", reaction="gauss",
                                          mobility="gauss", gauss_degree=SCHEMES["gauss_all"].gauss_degree)


def test_the_command_line_takes_the_scheme_s_flags(tmp_path):
    import json

    from fem_avalanche.cli import main
    out = tmp_path / "s"
    assert main(["soliton", "--m", "60", "--dx", "0.5", "--reaction", "gauss", "--mass-h", "consistent",
                 "--gauss-degree", "6", "--out", str(out)]) == 0
    rec = json.loads((out / "soliton.json").read_text())  # the rest: the line's default, lumped
    assert rec["scheme"] == dict(mass_h="consistent", mass_A="lumped", reaction="gauss", mobility="centroid",
                                 gauss_degree=6)
    lib = soliton_task(PARAMS, m=60.0, dx=0.5, scheme=replace(LUMPED, reaction="gauss", mass_h="consistent",
                                                              gauss_degree=6))
    assert rec["V"] == lib.soliton.V
    other = soliton_task(PARAMS, m=60.0, dx=0.5, scheme=replace(LUMPED, reaction="gauss", mass_h="consistent",
                                                                gauss_degree=2))
    assert other.soliton.V != lib.soliton.V  # the flag reached the line's rule
