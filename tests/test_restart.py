"""A run stopped at a checkpoint and restarted repeats the uninterrupted run to round-off."""
import numpy as np

from fem_avalanche.runner import checkpoint
from fem_avalanche.runner.output import load_front, read_diagnostics
from fem_avalanche.runner.simulation import Simulation

from conftest import small_config


def test_restart_reproduces_uninterrupted_run(tmp_path):
    base = dict(mesh=dict(Lx=40.0, Ly=4.0, dx=0.5), initial=dict(x_center=10.0, noise=0.02),
                output=dict(interval=3.0), time=dict(rtol=1e-2, atol=1e-2))
    full = small_config(**base).updated(time=dict(t_end=6.0))
    Simulation(full).run(str(tmp_path / "full"))

    Simulation(full.updated(time=dict(t_end=3.0))).run(str(tmp_path / "split"))
    Simulation(full).run(str(tmp_path / "split"), restart=True)

    a, b = checkpoint.read(str(tmp_path / "full")), checkpoint.read(str(tmp_path / "split"))
    assert a["states"][-1].shape == b["states"][-1].shape
    assert np.abs(a["states"][-1] - b["states"][-1]).max() <= 1e-12 * np.abs(a["states"][-1]).max()
    assert a["times"][-1] == b["times"][-1] == 6.0
    da = read_diagnostics(str(tmp_path / "full" / "diagnostics.csv"))
    db = read_diagnostics(str(tmp_path / "split" / "diagnostics.csv"))
    np.testing.assert_array_equal(da["step"], db["step"])  # no rows lost or repeated
    np.testing.assert_allclose(da["t"], db["t"], rtol=1e-14)
    split = tmp_path / "split"
    assert (split / "fields_000002.vtu").exists() and not (split / "fields_000003.vtu").exists()
    fa, fb = load_front(str(tmp_path / "full")), load_front(str(tmp_path / "split"))
    np.testing.assert_allclose(fa["t"], fb["t"], rtol=1e-14)  # x0(y, t) at every step, none repeated
    np.testing.assert_allclose(fa["x0"], fb["x0"], rtol=1e-10)
    assert len(fa["t"]) == len(da["t"]) + 1  # the initial state, then every step
    np.testing.assert_allclose(fa["x0"][1:].mean(1), da["x0_mean"], rtol=1e-12)


def test_restart_with_amg_reproduces_uninterrupted_run(tmp_path):
    """The AMG path keeps preconditioners across steps; checkpoints reset them, so a restart
    still repeats the uninterrupted run (to round-off, not just to the Krylov tolerance)."""
    def cfg(t_end):
        return small_config(mesh=dict(Lx=40.0, Ly=4.0, dx=0.5), initial=dict(x_center=10.0, noise=0.02),
                            output=dict(interval=1.5), time=dict(t_end=t_end, rtol=1e-2, atol=1e-2),
                            solver=dict(linear="amg", amg_reuse_steps=5))
    Simulation(cfg(3.0)).run(str(tmp_path / "full"))
    Simulation(cfg(1.5)).run(str(tmp_path / "split"))
    Simulation(cfg(3.0)).run(str(tmp_path / "split"), restart=True)
    a, b = checkpoint.read(str(tmp_path / "full")), checkpoint.read(str(tmp_path / "split"))
    assert np.abs(a["states"][-1] - b["states"][-1]).max() <= 1e-12 * np.abs(a["states"][-1]).max()
    d = read_diagnostics(str(tmp_path / "full" / "diagnostics.csv"))
    assert d["krylov_iterations"].sum() > d["newton_iterations"].sum()  # GMRES really ran
    assert np.abs(d["mass_drift"]).max() < 1e-10  # inexact Krylov solves do not leak mass
