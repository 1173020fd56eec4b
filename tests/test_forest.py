"""A distributed adapted mesh: each rank refines its own base cells (meshing/forest.py,
solver/adapted.py), and the pieces are the serial adapted mesh, numbered alike on any rank count.

The pieces are made under ``mpirun`` (tests/adapted_piece.py, in the MPI environment of
test_mpi.py; skipped without one); the homes of the nodes are checked on one process.
"""
import os

import numpy as np
import pytest
from test_mpi import mpirun, needs_mpi

from fem_avalanche.meshing.adapt import Adapter, base_domain
from fem_avalanche.meshing.forest import Forest, seam_key
from fem_avalanche.meshing.geometry import barycentric

from conftest import small_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "tests", "adapted_piece.py")
TIGHT = dict(krylov_rtol=1e-13, krylov_forcing=1e-13, newton_tol=1e-5)
CASES = {
    # Fig. 3's patch with lattice noise (periodic in x and y)
    "periodic": dict(mesh=dict(Lx=120.0, Ly=64.0), parameters=dict(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0),
                     initial=dict(h0=2.285, dh=2.0, width=20.0, x_center=50.0, noise=0.2, noise_length=8.0),
                     adapt=dict(enabled=True, dx_min=0.5, dx_max=4.0)),
    # a gmsh chute with walls, an inflow, an outflow and a cylinder
    "chute": dict(mesh=dict(kind="file", file=os.path.join(ROOT, "meshes", "chute_cylinder.msh")),
                  initial=dict(x_center=30.0, width=10.0, noise=0.2, noise_length=6.0),
                  adapt=dict(enabled=True, dx_min=0.4, dx_max=1.6)),
}


def case_config(name):
    sections = {k: dict(v) for k, v in CASES[name].items()}
    sections["solver"] = dict(TIGHT)
    return small_config(**sections)


@pytest.fixture(scope="module", params=sorted(CASES))
def pieces(request, tmp_path_factory):
    """rank count -> what tests/adapted_piece.py wrote for the case on that many ranks."""
    root = tmp_path_factory.mktemp(f"forest-{request.param}")
    path = root / "case.toml"
    path.write_text(case_config(request.param).to_toml())
    out = {"case": request.param}
    for n in (1, 2, 4):
        done = mpirun(n, str(path), str(root / f"r{n}.npz"), "3", script=SCRIPT, spin=False)
        assert done.returncode == 0, done.stderr
        with np.load(root / f"r{n}.npz") as z:
            out[n] = {k: z[k] for k in z.files}
    return out


@needs_mpi
@pytest.mark.parametrize("n", [1, 2, 4])
def test_the_pieces_are_the_serial_adapted_mesh(pieces, n):
    r = pieces[n]
    assert len(r["cells"]) == len(r["serial_cells"]) == int(r["total_cells"])
    assert set(r["cells"].tolist()) == set(r["serial_cells"].tolist())  # cell for cell, by centroid
    assert np.array_equal(np.sort(r["dofs"]), np.sort(r["serial_dofs"]))
    # the owned rows of F and J on a piece are the serial mesh's: its ghost layer is complete
    assert float(r["dF"]) < 1e-13 and float(r["dJ"]) < 1e-13


@needs_mpi
@pytest.mark.parametrize("n", [2, 4])
def test_the_numbering_and_the_steps_do_not_depend_on_the_ranks(pieces, n):
    one, many = pieces[1], pieces[n]
    assert np.array_equal(one["cells"], many["cells"]) and np.array_equal(one["dofs"], many["dofs"])
    scale = np.abs(one["h"]).max()
    assert np.abs(many["h"] - one["h"]).max() <= 1e-8 * scale
    assert np.abs(many["A"] - one["A"]).max() <= 1e-8 * max(np.abs(one["A"]).max(), 1.0)
    # each rank's elements within 1.2x of the mean (PT-Scotch on the base cells, weighted)
    cells = many["owned_cells"]
    assert len(cells) == n and cells.max() <= 1.2 * cells.mean()


@needs_mpi
@pytest.mark.parametrize("pieces", ["periodic"], indirect=True)
@pytest.mark.parametrize("n", [1, 2, 4])
def test_the_mass_of_a_periodic_run_on_the_pieces_is_exact(pieces, n):
    m = pieces[n]["mass"]
    assert np.ptp(m) <= 1e-13 * m[0]


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_node_has_the_smallest_base_cell_that_contains_it_as_home(name):
    """Forest.homes against a search of every base cell near the node."""
    cfg = case_config(name)
    adapter = Adapter(base_domain(cfg.mesh, cfg.adapt), cfg.adapt)
    d = adapter.base
    for _ in range(2):
        d = adapter.adapted(d, cfg.initial(d))
    forest = Forest(adapter)
    mesh, parent = forest.refined(np.ones(forest.ncells, bool), adapter._tree(adapter.core))
    home = forest.homes(mesh, parent, "node")
    dof_home = forest.homes(mesh, parent, "dof")
    bp, bt = adapter.base.mesh.p, adapter.base.mesh.t
    rng = np.random.default_rng(0)
    for i in rng.choice(mesh.p.shape[1], 400, replace=False):
        lam = barycentric(bp, bt, np.repeat(mesh.p[:, [i]], bt.shape[1], axis=1))
        holders = np.flatnonzero(lam.min(0) > -1e-9)
        assert home[i] == holders.min()
    # a dof's home: the smallest over its periodic images
    key = seam_key(mesh.p, adapter.base.bbox, adapter.base.periodic)
    for k in np.unique(key)[:: max(1, len(np.unique(key)) // 300)]:
        images = np.flatnonzero(key == k)
        assert np.all(dof_home[images] == home[images].min())
