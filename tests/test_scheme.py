"""The scheme's choices ([scheme]): the consistent mass matrix is scikit-fem's int phi_i phi_j on
the stiffness pattern, its Jacobian is the residual's derivative, and every choice keeps the mass
exact and a static deposit still."""
import dataclasses
import os

import numpy as np
import pytest
from skfem import Basis, BilinearForm, ElementTriP1, asm

import fem_avalanche as fa
from fem_avalanche.solver.timestep import BDF2

from conftest import MESHES, small_config

LUMPED = fa.SchemeSettings.lumped()
CONSISTENT = dataclasses.replace(LUMPED, mass_h="consistent", mass_A="consistent")


@BilinearForm
def mass(u, v, w):
    return u * v


@pytest.mark.parametrize("make", [lambda: fa.meshing.rectangle(12.0, 6.0, 1.0),
                                  lambda: fa.meshing.load_mesh(os.path.join(MESHES, "chute_small.msh"))])
def test_consistent_mass_is_skfem_s_on_the_stiffness_pattern(make):
    dom = make()
    S = fa.solver.P1System(dom, fa.Parameters())
    M = S.consistent_mass
    ref = (dom.P.T @ asm(mass, Basis(dom.mesh, ElementTriP1())) @ dom.P).toarray()  # exact for P1 x P1
    np.testing.assert_allclose(M.toarray(), ref, rtol=1e-13, atol=1e-15 * np.abs(ref).max())
    assert np.array_equal(M.indices, S.indices) and np.array_equal(M.indptr, S.indptr)
    np.testing.assert_allclose(np.asarray(M.sum(1)).ravel(), S.mass, rtol=1e-13)  # row sums: lumped


@pytest.mark.parametrize("scheme", [CONSISTENT, dataclasses.replace(LUMPED, mass_h="consistent"),
                                    dataclasses.replace(LUMPED, mass_A="consistent"), fa.SchemeSettings()])
def test_the_step_jacobian_is_the_residual_s_derivative(scheme):
    """BDF2's residual with the consistent mass and its Jacobian, against central differences,
    on a chute (inflow rows held, outflow) in a direction that moves every unknown."""
    dom = fa.meshing.load_mesh(os.path.join(MESHES, "chute_small.msh"))
    S = fa.solver.P1System(dom, fa.Parameters(), scheme)
    st = BDF2(S, fa.TimeOptions(), fa.SolverOptions(linear="direct"), u_dirichlet=(2.285, 0.0))
    rng = np.random.default_rng(1)
    u0 = np.concatenate([2.3 + 0.2 * rng.random(S.n), 0.2 + 0.5 * rng.random(S.n)])
    state = dataclasses.replace(st.initial_state(u0), times=[0.0, 0.1], states=[u0 * 0.99, u0])
    a0, hist = st.history(state, 0.05)
    u = u0 + 0.01 * rng.normal(size=2 * S.n)
    R, B = st.residual(u, hist, a0, 0.05, True)
    v = rng.normal(size=2 * S.n)
    eps = 1e-6
    fd = (st.residual(u + eps * v, hist, a0, 0.05, False)[0] - st.residual(u - eps * v, hist, a0, 0.05, False)[0])
    fd /= 2 * eps
    assert np.abs(B.matvec(v) - fd).max() <= 1e-6 * np.abs(fd).max()


def test_consistent_mass_keeps_the_mass_exact_and_a_deposit_still(tmp_path):
    """A closed periodic run with both consistent mass matrices: the mass drift is round-off; a
    deposit without any fluidization (A0 = 0) does not move by a single bit."""
    cfg = small_config(mesh=dict(Lx=40.0, Ly=2.0, dx=0.5), initial=dict(x_center=15.0), time=dict(t_end=3.0))
    cfg = cfg.updated(scheme=dict(mass_h="consistent", mass_A="consistent"))
    d = fa.load_run(_run(cfg, tmp_path / "moving")).diagnostics
    assert np.abs(d["mass_drift"]).max() < 1e-13 and d["A_max"][-1] > 0.1
    still = cfg.updated(initial=dict(A0=0.0))
    sim = fa.Simulation(still)
    sim.run(str(tmp_path / "still"))
    np.testing.assert_array_equal(sim.h, sim.u0[: sim.system.n])
    assert not sim.A.any()


def _run(cfg, out):
    fa.Simulation(cfg).run(str(out))
    return str(out)


def test_the_default_scheme_is_gauss_and_consistent_and_each_choice_is_live(tmp_path):
    """[scheme] left at its defaults is the Gauss rules with consistent masses, bit for bit; the
    lumped scheme and a lumped A-mass alone each move the front."""
    cfg = small_config(mesh=dict(Lx=40.0, Ly=2.0, dx=0.5), initial=dict(x_center=15.0), time=dict(t_end=2.0))
    base = fa.load_run(_run(cfg, tmp_path / "a")).diagnostics
    same = fa.load_run(_run(cfg.updated(scheme=dict(mass_h="consistent", mass_A="consistent", reaction="gauss",
                                                    mobility="gauss")), tmp_path / "b")).diagnostics
    assert np.array_equal(base["centroid_x_mean"], same["centroid_x_mean"])
    for i, other in enumerate((dataclasses.asdict(LUMPED), dict(mass_A="lumped"))):
        d = fa.load_run(_run(cfg.updated(scheme=other), tmp_path / f"c{i}")).diagnostics
        assert not np.array_equal(base["centroid_x_mean"][-1], d["centroid_x_mean"][-1])


@pytest.mark.parametrize("scheme", [CONSISTENT, dataclasses.replace(LUMPED, reaction="gauss"), fa.SchemeSettings()])
def test_the_manufactured_solution_converges_at_order_2_with_every_choice(scheme):
    st = fa.convergence("space", levels=[8, 16, 32], scheme=scheme)
    orders = st.finest_orders()
    assert orders["L2_h"] > 1.8 and orders["L2_A"] > 1.8 and orders["H1_h"] > 0.9 and orders["H1_A"] > 0.9


def test_a_bad_scheme_names_its_key():
    with pytest.raises(fa.ConfigError, match="scheme.mass_A"):
        fa.SchemeSettings(mass_A="diagonal")


@pytest.mark.parametrize("reaction, mobility, varying, degree", [
    ("gauss", "centroid", False, 4), ("gauss", "centroid", True, 4), ("gauss", "gauss", True, 4),
    ("gauss", "gauss", True, 2), ("gauss", "gauss", False, 6), ("nodal", "gauss", True, 2)])
def test_gauss_rules_are_skfem_s_and_their_jacobian_exact(reaction, mobility, varying, degree):
    """The reaction and/or the mobility by the Gauss rule of each degree: F and every Jacobian block
    equal skfem.asm of the model's own forms with those rules (to round-off), and dF/du is F's
    derivative, on walls, an inflow, an outflow and a varying inclination (the transport's 1/phi
    is the element centroid's with either mobility rule). A > 0 where the mobility is Gauss: A+
    has a kink at 0."""
    from fem_avalanche.solver.reference import reference_evaluate

    dom = fa.meshing.rectangle(12.0, 6.0, 1.0, left="outflow", right="inflow", bottom="wall", top="wall")
    x = dom.dof_coords[0]
    fields = dict(delta0=1.16 - 0.05 * np.cos(x / 5)) if varying else None
    if varying:
        fields["phi"] = 0.5 + 0.1 * np.sin(x / 7)
    scheme = fa.SchemeSettings(reaction=reaction, mobility=mobility, gauss_degree=degree)
    S = fa.solver.P1System(dom, fa.Parameters(), scheme, fields=fields)
    rng = np.random.default_rng(0)
    u = np.concatenate([2.0 + rng.random(S.n), rng.random(S.n) + (0.05 if mobility == "gauss" else -0.1)])
    F, B = S.evaluate(u)
    Fr, Br = reference_evaluate(dom, fa.Parameters(), u, fields=fields, scheme=scheme)
    np.testing.assert_allclose(F, Fr, rtol=0, atol=1e-13 * np.abs(Fr).max())
    for k in ("hh", "hA", "Ah", "AA"):
        ref = getattr(Br, k).toarray()
        np.testing.assert_allclose(getattr(B, k).toarray(), ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    v = rng.normal(size=2 * S.n)
    fd = (S.evaluate(u + 1e-6 * v, jacobian=False)[0] - S.evaluate(u - 1e-6 * v, jacobian=False)[0]) / 2e-6
    assert np.abs(B.matvec(v) - fd).max() <= 1e-8 * np.abs(fd).max()
    for other in ({"reaction": "nodal", "mobility": "centroid"},
                  {"reaction": reaction, "mobility": mobility, "gauss_degree": 6 if degree == 4 else 4}):
        F_other = fa.solver.P1System(dom, fa.Parameters(), fa.SchemeSettings(**other), fields=fields).evaluate(u)[0]
        assert np.abs(F_other - F).max() > 1e-6 * np.abs(F).max()  # another rule, another F


@pytest.mark.parametrize("scheme", [LUMPED, CONSISTENT, dataclasses.replace(LUMPED, mass_A="consistent")])
def test_one_scheme_sets_the_rules_and_the_masses(scheme):
    """The system is built from one scheme and the stepper takes its masses from it: no stepper
    can be given other masses than the system's rules were chosen with."""
    S = fa.solver.P1System(fa.meshing.rectangle(4.0, 2.0, 1.0), fa.Parameters(), scheme)
    st = BDF2(S)
    assert S.scheme is scheme and (S.reaction, S.mobility) == (scheme.reaction, scheme.mobility)
    assert (st.M_h is None, st.M_A is None) == (scheme.mass_h == "lumped", scheme.mass_A == "lumped")
    with pytest.raises(TypeError, match="scheme"):
        BDF2(S, scheme=scheme)


def test_the_scheme_says_what_it_integrates_how():
    assert fa.SchemeSettings().describe() == ("consistent masses; the reaction and the mobility by the 3-point"
                                              " Gauss rule (degree 2)")
    assert LUMPED.describe() == "lumped masses; the reaction at the vertices, the mobility at the centroid"
    mixed = dataclasses.replace(LUMPED, mass_h="consistent", reaction="gauss", gauss_degree=6)
    assert mixed.describe() == ("consistent h-, lumped A-mass; the reaction by the 12-point Gauss rule (degree 6),"
                                " the mobility at the centroid")


def test_gauss_degree_is_checked_and_followed_by_the_line_tools():
    """scheme.gauss_degree: a rule scikit-fem has with positive weights, else the key is named;
    the line's rule is Gauss-Legendre exact to one degree more (2 points for 2, 3 for 4)."""
    from fem_avalanche.onedim.steady import line_rules

    for bad in (3, 0, 2.0):
        with pytest.raises(fa.ConfigError, match="scheme.gauss_degree"):
            fa.SchemeSettings(gauss_degree=bad)
    S = fa.solver.P1System(fa.meshing.rectangle(4.0, 2.0, 1.0), fa.Parameters(),
                           dataclasses.replace(LUMPED, gauss_degree=6))
    assert (S.reaction, S.mobility, S.gauss_w.size) == ("nodal", "centroid", 12)
    for degree, points in ((2, 2), (4, 3), (6, 4)):
        reaction, mob = line_rules(fa.SchemeSettings(gauss_degree=degree))
        X, W = reaction
        assert X.shape == (1, points) and W.sum() == pytest.approx(1.0) and reaction is mob
        f = np.polynomial.Polynomial(np.arange(1.0, degree + 3))  # degree + 1: integrated exactly
        assert W @ f(X[0]) == pytest.approx(f.integ()(1.0), rel=1e-13)
    lumped_rules = line_rules(dataclasses.replace(LUMPED, gauss_degree=2))
    assert lumped_rules[0][1].size == 2 and lumped_rules[1][1].size == 1  # the vertex and midpoint rules


def test_gauss_reaction_keeps_the_mass_exact_and_a_deposit_still(tmp_path):
    cfg = small_config(mesh=dict(Lx=40.0, Ly=2.0, dx=0.5), initial=dict(x_center=15.0), time=dict(t_end=3.0))
    cfg = cfg.updated(scheme=dict(reaction="gauss", mobility="gauss", mass_h="consistent", mass_A="consistent"))
    d = fa.load_run(_run(cfg, tmp_path / "moving")).diagnostics
    assert np.abs(d["mass_drift"]).max() < 1e-13 and d["A_max"][-1] > 0.1
    sim = fa.Simulation(cfg.updated(initial=dict(A0=0.0)))
    sim.run(str(tmp_path / "still"))
    np.testing.assert_array_equal(sim.h, sim.u0[: sim.system.n])
    assert not sim.A.any()


def test_gauss_rules_give_the_same_bits_on_one_thread_and_on_two():
    """The Gauss kernels (element loops, then a gather per CSR slot) on a mesh large enough to be
    threaded: F and every block bit for bit the same on one numba thread and on two. In a
    subprocess with two numba threads (a test worker has one)."""
    import subprocess
    import sys

    code = """
import numba, numpy as np
import fem_avalanche as fa
dom = fa.meshing.rectangle(48, 24, 0.2)
x = dom.dof_coords[0]
S = fa.solver.P1System(dom, fa.Parameters(), fa.SchemeSettings(reaction="gauss", mobility="gauss"),
                fields=dict(delta0=1.16 - 0.05 * np.cos(x / 5)))
rng = np.random.default_rng(0)
u = np.concatenate([2.0 + rng.random(S.n), rng.random(S.n) + 0.05])
out = {}
for threads in (1, 2):
    numba.set_num_threads(threads)
    F, B = S.evaluate(u)
    out[threads] = np.concatenate([F, B.hh.data, B.hA.data, B.Ah.data, B.AA.data])
assert np.array_equal(out[1], out[2])
from fem_avalanche import parallel
assert S.t.shape[1] >= parallel.SERIAL_BELOW  # the threaded side of the threshold
"""
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_a_front_coarser_than_the_default_rules_were_checked_at_is_warned_of(tmp_path, caplog):
    cfg = small_config(mesh=dict(Lx=20.0, Ly=2.0, dx=1.0), initial=dict(x_center=8.0), time=dict(t_end=0.2))
    for name, c, warned in (("coarse", cfg, True), ("lumped", cfg.updated(scheme=dataclasses.asdict(LUMPED)), False),
                            ("fine", cfg.updated(mesh=dict(dx=0.5)), False)):
        caplog.clear()
        with caplog.at_level("WARNING", logger="fem_avalanche"):
            _run(c, tmp_path / name)
        notes = [r for r in caplog.records if getattr(r, "event", None) == "scheme"]
        assert bool(notes) == warned, name
        if warned:
            assert "cells of 1 at the front" in notes[0].getMessage() and "lumped" in notes[0].getMessage()
