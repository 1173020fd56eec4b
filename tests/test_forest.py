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
    # Fig. 3's patch with lattice noise (periodic in x and y), a fine zone at the tip and one in the body
    "periodic": dict(mesh=dict(Lx=120.0, Ly=64.0), parameters=dict(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0),
                     initial=dict(h0=2.285, dh=2.0, width=20.0, x_center=50.0, noise=0.2, noise_length=8.0),
                     adapt=dict(enabled=True, dx_min=0.5, dx_max=4.0, grad_h=0.2, grad_A=0.05, body_dx=1.0)),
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
    mesh, parent = forest.refined(np.ones(forest.ncells, bool), adapter.zones_of(adapter.core))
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


# -- runs on the distributed adapted mesh --------------------------------------------------------------

RUN = dict(mesh=dict(Lx=60.0, Ly=12.0), initial=dict(x_center=15.0, width=10.0, noise=0.05, noise_length=3.0, seed=2),
           time=dict(t_end=2.0, rtol=1e-2, atol=1e-2), output=dict(interval=1.0),
           adapt=dict(enabled=True, dx_min=0.5, dx_max=2.0, buffer=3.0, interval=3, grad_h=0.2, grad_A=0.05,
                      body_dx=1.0), solver=TIGHT)  # two fine zones: the tip's and the body's


def by_point(frame):
    """The frame's points and fields in the order of their coordinates (x, then y)."""
    p = frame.points[:, :2]
    order = np.lexsort((p[:, 1], p[:, 0]))
    return p[order], {k: frame.point_data[k][order] for k in ("h", "A")}


def same_adaptive_run(a, b, rtol=1e-8):
    """Runs a and b took the same steps, adapted alike, and end in the same fields (matched by their
    nodes' coordinates: the serial mesh numbers them in its own order)."""
    from test_distributed import SKIP

    from fem_avalanche.runner import checkpoint
    from fem_avalanche.runner.output import read_diagnostics, read_frame, read_series
    ca, cb = checkpoint.read(a), checkpoint.read(b)
    assert int(ca["steps"]) == int(cb["steps"])
    np.testing.assert_allclose(cb["times"], ca["times"], rtol=rtol, atol=0)
    da, db = read_diagnostics(os.path.join(a, "diagnostics.csv")), read_diagnostics(os.path.join(b, "diagnostics.csv"))
    for k in da:
        if k not in SKIP:
            scale = max(np.abs(da[k]).max(), 1e-300)
            assert np.abs(np.asarray(db[k]) - da[k]).max() <= max(rtol * scale, 1e-12), k
    ra = np.genfromtxt(os.path.join(a, "adaptations.csv"), delimiter=",", names=True)
    rb = np.genfromtxt(os.path.join(b, "adaptations.csv"), delimiter=",", names=True)
    assert np.array_equal(ra["nodes"], rb["nodes"]) and np.array_equal(ra["step"], rb["step"])
    (ta, fa), (tb, fb) = read_series(a)[-1], read_series(b)[-1]
    assert ta == pytest.approx(tb, rel=1e-12)
    pa, va = by_point(read_frame(fa))
    pb, vb = by_point(read_frame(fb))
    assert np.array_equal(pa, pb)
    for k in ("h", "A"):
        assert np.abs(vb[k] - va[k]).max() <= rtol * np.abs(va[k]).max(), k


@pytest.fixture(scope="module")
def adaptive(tmp_path_factory):
    """An adaptive periodic run with lattice noise: serially (scipy), and a path to its config."""
    from fem_avalanche.runner.simulation import Simulation
    root = tmp_path_factory.mktemp("forest-runs")
    cfg = small_config(**{k: dict(v) for k, v in RUN.items()})
    (root / "run.toml").write_text(cfg.to_toml())
    Simulation(cfg).run(str(root / "serial"))
    return root


def run_on(n, root, name, *extra):
    out = str(root / name)
    done = mpirun(n, "run", str(root / "run.toml"), "--out", out, *extra, spin=False)
    assert done.returncode == 0, done.stderr
    return out, done.stdout


@needs_mpi
@pytest.mark.parametrize("n", [2, pytest.param(1, marks=pytest.mark.slow), pytest.param(4, marks=pytest.mark.slow)])
def test_an_adaptive_run_on_any_rank_count_is_the_serial_run(adaptive, n):
    import csv
    out, stdout = run_on(n, adaptive, f"ranks{n}")
    same_adaptive_run(str(adaptive / "serial"), out)
    from fem_avalanche.runner.output import read_diagnostics
    assert np.abs(read_diagnostics(os.path.join(out, "diagnostics.csv"))["mass_drift"]).max() < 1e-13
    with open(os.path.join(out, "ranks.csv")) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n and "owned nodes" in stdout
    cells = np.array([int(r["owned_cells"]) for r in rows])
    assert cells.max() <= 1.25 * cells.mean()  # the base cells rebalanced as the mesh grew
    for r in rows:  # its own cells and a ghost layer, not the whole mesh
        assert int(r["owned_cells"]) <= int(r["cells"]) < cells.sum() or n == 1


@needs_mpi
@pytest.mark.parametrize("first,then", [(2, 1), (1, 2), pytest.param(4, 2, marks=pytest.mark.slow)])
def test_an_adaptive_run_continues_on_another_rank_count(adaptive, first, then):
    out, _ = run_on(first, adaptive, f"restart{first}{then}", "--set", "time.t_end=1.0")
    run_on(then, adaptive, f"restart{first}{then}", "--restart")
    same_adaptive_run(str(adaptive / "serial"), out)


@needs_mpi
def test_an_adaptive_checkpoint_of_one_process_is_refused_by_mpi_and_the_other_way(adaptive):
    """Their meshes are numbered apart (the serial path's order against the base cells' homes)."""
    from conftest import call
    out = str(adaptive / "one")
    assert call(["run", str(adaptive / "run.toml"), "--out", out, "--set", "time.t_end=1.0"]) == 0
    done = mpirun(2, "run", str(adaptive / "run.toml"), "--out", out, "--restart", spin=False)
    assert done.returncode == 2 and "written in one process" in done.stderr
    mpi, _ = run_on(2, adaptive, "mpi", "--set", "time.t_end=1.0")
    assert call(["run", str(adaptive / "run.toml"), "--out", mpi, "--restart"]) == 2


@needs_mpi
def test_an_adaptive_run_stopped_and_continued_on_as_many_ranks_repeats_it_bit_for_bit(adaptive):
    """The stop's checkpoint keeps the base cells' owners and the kept preconditioners: on as many
    ranks the mesh, its pieces and PETSc's solver are made again, and the run ends in the bits of
    the one that was not stopped (so the same run twice gives the same bits, too)."""
    import subprocess
    import time

    from fem_avalanche.runner import checkpoint
    from fem_avalanche.runner.output import read_diagnostics
    loose = ["--set", "solver.newton_tol=0.1", "--set", "solver.krylov_forcing=0.01", "--set",
             "solver.krylov_rtol=1e-9", "--set", "time.t_end=4.0", "--set", "output.interval=4.0"]
    whole, _ = run_on(2, adaptive, "whole", *loose)
    total = len(open(os.path.join(whole, "diagnostics.csv")).readlines()) - 1
    out, stop = str(adaptive / "cut"), str(adaptive / "STOP")
    job = mpirun(2, "run", str(adaptive / "run.toml"), "--out", out, *loose, "--stop-file", stop, wait=False,
                 spin=False)
    diag, deadline = os.path.join(out, "diagnostics.csv"), time.time() + 300
    while time.time() < deadline and not (os.path.exists(diag) and len(open(diag).readlines()) > total // 3):
        time.sleep(0.02)
    open(stop, "w").close()
    try:
        _, err = job.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        job.kill()
        raise
    assert job.returncode == 1, err
    assert 0 < float(checkpoint.read(out)["times"][-1]) < 4.0
    run_on(2, adaptive, "cut", "--restart", *loose)
    a, b = checkpoint.manifest(whole), checkpoint.manifest(out)
    assert np.array_equal(a["times"], b["times"]) and np.array_equal(a["adapt_owner"], b["adapt_owner"])
    for r in range(2):
        pa = np.load(os.path.join(whole, checkpoint.piece_name(int(a["steps"]), r)))
        pb = np.load(os.path.join(out, checkpoint.piece_name(int(b["steps"]), r)))
        assert np.array_equal(pa["natural"], pb["natural"]) and np.array_equal(pa["states"], pb["states"])
    da, db = read_diagnostics(os.path.join(whole, "diagnostics.csv")), read_diagnostics(diag)
    assert np.array_equal(da["krylov_iterations"], db["krylov_iterations"])


@needs_mpi
def test_the_lab_chute_shrunk_runs_on_two_ranks_with_its_discharge_balanced(tmp_path):
    """examples/lab_chute.toml (walls, an outflow; 8000 x 1600 at dx_min = 0.25, docs/parallel.md)
    on a 200 x 40 patch at dx_min = 1: it starts, adapts and steps on the distributed mesh."""
    import csv

    from fem_avalanche.runner.output import read_diagnostics
    out = str(tmp_path / "lab")
    done = mpirun(2, "run", os.path.join(ROOT, "examples", "lab_chute.toml"), "--out", out, "--set", "mesh.Lx=200",
                  "--set", "mesh.Ly=40", "--set", "adapt.dx_min=1.0", "--set", "adapt.dx_max=4.0", "--set",
                  "time.t_end=1.0", "--set", "output.interval=0.5",
                  *[a for k, v in TIGHT.items() for a in ("--set", f"solver.{k}={v}")], spin=False)
    assert done.returncode == 0, done.stderr
    d = read_diagnostics(os.path.join(out, "diagnostics.csv"))
    assert d["t"][-1] == 1.0 and np.abs(d["mass_balance"]).max() < 1e-8  # to the solver's tolerances
    with open(os.path.join(out, "ranks.csv")) as f:
        assert len(list(csv.DictReader(f))) == 2
