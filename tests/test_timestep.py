"""Time stepping: exact mass conservation, a static deposit stays still, quadratic Newton,
positivity, and mesh-independence of the front speed."""
import os

import numpy as np
import pytest

from fem_avalanche.config import loader as config
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.simulation import Simulation

from conftest import EXAMPLES, MESHES, small_config

SHORT = dict(time=dict(t_end=4.0, rtol=1e-2, atol=1e-2), output=dict(interval=2.0))


@pytest.mark.parametrize("mesh_cfg", [
    dict(kind="rectangle", Lx=60.0, Ly=6.0, dx=0.75),
    dict(kind="unstructured", Lx=60.0, Ly=6.0, dx=0.9),
    dict(kind="file", file=os.path.join(MESHES, "strip_walled.msh"), periodic="x"),
], ids=["structured", "unstructured", "walls+periodic"])
def test_mass_is_conserved_to_round_off(mesh_cfg, tmp_path):
    cfg = small_config(mesh=mesh_cfg, initial=dict(x_center=15.0, noise=0.05), **SHORT)
    Simulation(cfg).run(str(tmp_path))
    d = read_diagnostics(str(tmp_path / "diagnostics.csv"))
    assert d["A_max"][-1] > 0.1  # the avalanche is alive: something moved
    assert np.abs(d["mass_drift"]).max() < 1e-10


@pytest.mark.parametrize("dh", [0.0, 2.0])
def test_static_deposit_stays_exactly_still(dh, tmp_path):
    """With A = 0 the diffusion of h vanishes and A = 0 is a steady state: nothing may move,
    not even a bump (the deposit is static)."""
    cfg = small_config(mesh=dict(Lx=30.0, Ly=4.0, dx=1.0), initial=dict(A0=0.0, dh=dh, x_center=10.0),
                       time=dict(t_end=20.0), output=dict(interval=20.0))
    sim = Simulation(cfg)
    u0 = sim.initial(sim.domain)
    sim.run(str(tmp_path))
    from fem_avalanche.runner import checkpoint
    u = checkpoint.read(str(tmp_path))["states"][-1]
    assert np.array_equal(u, u0)


def test_newton_converges_quadratically():
    cfg = small_config(mesh=dict(Lx=40.0, Ly=4.0, dx=0.5), initial=dict(x_center=10.0, noise=0.02),
                       solver=dict(newton_tol=1e-10))
    sim = Simulation(cfg)
    st = sim.stepper
    state = st.initial_state(sim.initial(sim.domain))
    state, _ = st.step(state, 0.05)
    _, rep = st.solve_step(state, 0.5)  # a large step: many iterations from a poor guess
    r = np.array(rep.residuals)
    assert len(r) >= 4, r
    above = r[r > 1e-9 * r[0]]  # above round-off
    orders = np.log(above[2:] / above[1:-1]) / np.log(above[1:-1] / above[:-2])
    assert orders[-1] > 1.8, (r, orders)


def test_a_step_of_one_solve_is_newtons_solution_within_newton_tol():
    """A step accepted after one linear solve (its contraction predicted from the residual's
    decrease and the last step's) lies within newton_tol of the converged Newton solution."""
    import dataclasses
    import math

    from fem_avalanche.solver.timestep import BDF2

    cfg = small_config(mesh=dict(Lx=40.0, Ly=4.0, dx=0.5), initial=dict(x_center=10.0, noise=0.02),
                       solver=dict(newton_tol=0.1))
    sim = Simulation(cfg)
    st = sim.stepper
    exact = BDF2(sim.system, cfg.time, dataclasses.replace(cfg.solver, newton_tol=1e-10), u_dirichlet=(1.0, 0.0))
    state = st.initial_state(sim.initial(sim.domain))
    one = 0
    for _ in range(60):
        new, rep = st.step(state, state.dt_next)
        if rep.newton_iterations == 1 and rep.rejected == 0:
            u, _ = exact.solve_step(dataclasses.replace(state, newton_ratio=math.inf), rep.dt)  # no prediction
            assert st.weighted_norm(new.u - u, u) <= cfg.solver.newton_tol
            one += 1
        state = new
    assert np.isfinite(state.newton_ratio)
    assert one >= 20  # most steps took one solve
    for dt in (0.15, 0.2):  # 4-6x the controller's step: one solve would not do
        u, _ = exact.solve_step(dataclasses.replace(state, newton_ratio=math.inf), dt)
        blind, _ = st.solve_step(dataclasses.replace(state, newton_ratio=0.0), dt)  # theta_1 = 0: one solve
        assert st.weighted_norm(blind - u, u) > cfg.solver.newton_tol
        predicted, rep = st.solve_step(state, dt)
        assert rep.newton > 1 and st.weighted_norm(predicted - u, u) <= cfg.solver.newton_tol


def test_positivity_and_mass_over_the_quickstart(tmp_path):
    cfg = config.load(os.path.join(EXAMPLES, "quickstart.toml"), ["time.t_end=20.0"])
    Simulation(cfg).run(str(tmp_path))
    d = read_diagnostics(str(tmp_path / "diagnostics.csv"))
    assert d["h_min"].min() > 0
    assert d["A_min_raw"].min() >= -1e-15 * d["A_max"].max()  # A went negative by round-off at most
    assert np.abs(d["mass_drift"]).max() < 1e-10
    assert d["centroid_x_mean"][-1] - d["centroid_x_mean"][0] > 20  # it travelled


def test_structured_and_unstructured_meshes_give_the_same_front_speed(tmp_path):
    speeds = {}
    # a strip 2 wide (4 cells across): the planar front's speed is that of the quickstart's 4 wide
    for kind, dx in (("rectangle", 0.5), ("unstructured", 0.55)):
        cfg = config.load(os.path.join(EXAMPLES, "quickstart.toml"),
                          [f'mesh.kind="{kind}"', f"mesh.dx={dx}", "mesh.Ly=2.0", "time.t_end=30.0"])
        speeds[kind] = Simulation(cfg).run(str(tmp_path / kind)).front_speed
    assert speeds["rectangle"] > 1.0
    assert abs(speeds["unstructured"] / speeds["rectangle"] - 1) < 0.02, speeds


def test_open_chute_holds_the_inflow_state(tmp_path):
    """Inflow rows are u = (h_in, 0) exactly; material leaves through the outflow."""
    cfg = small_config(mesh=dict(kind="file", file=os.path.join(MESHES, "chute_small.msh")),
                       initial=dict(x_center=25.0, width=10.0), boundary=dict(h_in=2.5),
                       time=dict(t_end=8.0, rtol=1e-2, atol=1e-2), output=dict(interval=4.0))
    sim = Simulation(cfg)
    sim.run(str(tmp_path))
    from fem_avalanche.runner import checkpoint
    u = checkpoint.read(str(tmp_path))["states"][-1]
    S = sim.system
    assert len(S.dirichlet) > 0
    assert np.all(u[S.dirichlet] == 2.5) and np.all(u[S.n + S.dirichlet] == 0.0)
    d = read_diagnostics(str(tmp_path / "diagnostics.csv"))
    assert d["h_min"].min() > 0 and d["A_max"][-1] > 0.1
