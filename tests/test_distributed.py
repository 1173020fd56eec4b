"""The distributed mesh: each rank holds its cells and one ghost layer, and the run's answers do not
depend on how many ranks there are.

The runs go through ``mpirun`` in the MPI environment (test_mpi.py: ``.venv-mpi``); without one
those tests are skipped. The pieces' formats (the checkpoint's and the frames') are checked on
one process too, from pieces written here by hand.
"""
import csv
import os
import shutil
import subprocess

import meshio
import numpy as np
import pytest
from test_mpi import config, mpirun, needs_mpi

from fem_avalanche.errors import InputError
from fem_avalanche.meshing.domain import rectangle
from fem_avalanche.runner import checkpoint
from fem_avalanche.runner.output import _pvtu, read_diagnostics, read_frame
from fem_avalanche.runner.simulation import Simulation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SKIP = ("wall_seconds", "newton_iterations", "krylov_iterations", "residual")


def agree(a, b, rtol=1e-8):
    """The states, step times and diagnostics of runs a and b agree to rtol (relative)."""
    ca, cb = checkpoint.read(a), checkpoint.read(b)
    assert int(ca["steps"]) == int(cb["steps"])
    np.testing.assert_allclose(cb["times"], ca["times"], rtol=rtol, atol=0)
    assert cb["states"].shape == ca["states"].shape
    assert np.abs(cb["states"] - ca["states"]).max() <= rtol * np.abs(ca["states"]).max()
    da, db = read_diagnostics(os.path.join(a, "diagnostics.csv")), read_diagnostics(os.path.join(b, "diagnostics.csv"))
    for k in da:
        if k not in SKIP:
            scale = max(np.abs(da[k]).max(), 1e-300)
            assert np.abs(np.asarray(db[k]) - da[k]).max() <= max(rtol * scale, 1e-12), k


def ranks_csv(run):
    with open(os.path.join(run, "ranks.csv")) as f:
        return list(csv.DictReader(f))


class Runs:
    """One case's runs, made when first asked for: ``serial`` (scipy) and ``on(n)`` ranks."""

    def __init__(self, case, root):
        self.case, self.root = case, root
        cfg = config(case)
        self.config = str(root / "run.toml")
        (root / "run.toml").write_text(cfg.to_toml())
        self.serial = str(root / "serial")
        Simulation(cfg).run(self.serial)
        self._done, self.stdout = {}, {}

    def on(self, n):
        if n not in self._done:
            out = str(self.root / f"ranks{n}")
            done = mpirun(n, "run", self.config, "--out", out)
            assert done.returncode == 0, done.stderr
            self._done[n], self.stdout[n] = out, done.stdout
        return self._done[n]


@pytest.fixture(scope="module", params=["periodic", "chute"])
def runs(request, tmp_path_factory):
    """A periodic rectangle with noise, and a gmsh chute with walls, an inflow, an outflow and an
    obstacle."""
    return Runs(request.param, tmp_path_factory.mktemp(f"dist-{request.param}"))


@pytest.fixture(scope="module")
def periodic(tmp_path_factory):
    return Runs("periodic", tmp_path_factory.mktemp("dist-periodic-alone"))


@needs_mpi
@pytest.mark.parametrize("n", [2, pytest.param(1, marks=pytest.mark.slow), pytest.param(4, marks=pytest.mark.slow)])
def test_every_rank_count_gives_the_serial_run(runs, n):
    agree(runs.serial, runs.on(n))
    d = read_diagnostics(os.path.join(runs.on(n), "diagnostics.csv"))
    if runs.case == "periodic":  # closed: the mass is exact on any number of ranks
        assert np.abs(d["mass_drift"]).max() < 1e-13
    else:  # open: the discharge balance holds to the Newton residual
        assert np.abs(d["mass_balance"]).max() < 1e-8


@needs_mpi
@pytest.mark.parametrize("n", [2, pytest.param(4, marks=pytest.mark.slow)])
def test_each_rank_holds_its_share_and_a_ghost_layer(runs, n):
    dofs = checkpoint.read(runs.serial)["states"].shape[1] // 2
    rows = ranks_csv(runs.on(n))
    assert len(rows) == n
    owned = [int(r["owned_nodes"]) for r in rows]
    assert sum(owned) == dofs and max(owned) <= 1.2 * dofs / n  # every dof owned once, balanced
    cells = sum(int(r["owned_cells"]) for r in rows)
    for r in rows:
        # its cells and one layer more, not the whole mesh
        assert int(r["owned_cells"]) < int(r["cells"]) <= 1.3 * cells / n
        assert 0 < int(r["ghost_nodes"]) < 0.25 * int(r["owned_nodes"])
        assert int(r["ghost_values"]) == 2 * int(r["ghost_nodes"])
    assert f"{n} ranks: owned nodes" in runs.stdout[n]
    # each checkpoint piece holds its rank's dofs only, and together every dof once
    main = np.load(os.path.join(runs.on(n), "checkpoint.npz"))
    assert "states" not in main.files and int(main["pieces"]) == n
    natural = [np.load(os.path.join(runs.on(n), checkpoint.piece_name(int(main["steps"]), r)))["natural"]
               for r in range(n)]
    assert [len(x) for x in natural] == owned
    assert np.array_equal(np.sort(np.concatenate(natural)), np.arange(dofs))


@needs_mpi
@pytest.mark.parametrize("n", [2, pytest.param(4, marks=pytest.mark.slow)])
def test_the_frames_merge_into_the_serial_mesh(runs, n):
    serial = sorted(f for f in os.listdir(runs.serial) if f.endswith(".vtu") and f.startswith("fields_"))
    for name in serial:
        a = read_frame(os.path.join(runs.serial, name))
        b = read_frame(os.path.join(runs.on(n), name.replace(".vtu", ".pvtu")))
        assert np.array_equal(a.points, b.points)
        assert np.array_equal(a.cells_dict["triangle"], b.cells_dict["triangle"])
        for k in ("h", "A"):
            assert np.abs(b.point_data[k] - a.point_data[k]).max() <= 1e-8 * np.abs(a.point_data[k]).max()
    assert len([f for f in os.listdir(runs.on(n)) if f.startswith("fields_000000_p")]) == n
    from conftest import call
    assert call(["analyze", runs.on(n)]) == 0  # the tools that read frames take the merged ones


@needs_mpi
@pytest.mark.slow  # 2 -> 1 and 1 -> 2 run by default in test_mpi.py
@pytest.mark.parametrize("first,then", [(4, 2), (1, 4), (2, 1)])
def test_a_restart_on_any_rank_count_repeats_the_run(periodic, first, then):
    out = str(periodic.root / f"restart{first}{then}")
    done = mpirun(first, "run", periodic.config, "--out", out, "--set", "time.t_end=0.75")
    assert done.returncode == 0, done.stderr
    done = mpirun(then, "run", periodic.config, "--out", out, "--restart")
    assert done.returncode == 0, done.stderr
    agree(periodic.serial, out)
    main = np.load(os.path.join(out, "checkpoint.npz"))
    left = sorted(f for f in os.listdir(out) if f.startswith("checkpoint_"))
    assert left == [checkpoint.piece_name(int(main["steps"]), r) for r in range(then)]  # the old pieces went


@needs_mpi
@pytest.mark.slow
def test_a_distributed_run_continues_serially_and_a_serial_one_distributed(periodic, tmp_path):
    from conftest import call
    for first, then in (("mpi", "serial"), ("serial", "mpi")):
        out = str(tmp_path / f"{first}-{then}")
        for who, extra in ((first, ["--set", "time.t_end=0.75"]), (then, ["--restart"])):
            if who == "mpi":
                done = mpirun(2, "run", periodic.config, "--out", out, *extra)
                assert done.returncode == 0, done.stderr
            else:
                assert call(["run", periodic.config, "--out", out, *extra]) == 0
        agree(periodic.serial, out)


@needs_mpi
@pytest.mark.slow
@pytest.mark.skipif(not shutil.which("pvpython"), reason="no ParaView (pvpython)")
def test_paraview_opens_the_distributed_series_as_one(periodic):
    script = periodic.root / "open.py"
    run = periodic.on(2)
    script.write_text("from paraview.simple import *\n"
                      f"r = PVDReader(FileName={os.path.join(run, 'fields.pvd')!r})\n"
                      "r.UpdatePipeline(0.0)\n"
                      "d = servermanager.Fetch(MergeBlocks(Input=r))\n"
                      "print('POINTS', d.GetNumberOfPoints(), 'CELLS', d.GetNumberOfCells(),"
                      " 'TIMES', len(r.TimestepValues))\n")
    done = subprocess.run(["pvpython", "--force-offscreen-rendering", str(script)], capture_output=True,
                          text=True, timeout=300)
    words = done.stdout.split()
    assert "POINTS" in words, done.stdout + done.stderr
    serial = read_frame(os.path.join(periodic.serial, "fields_000000.vtu"))
    # the pieces' shared nodes appear once per piece; every cell once
    assert int(words[words.index("CELLS") + 1]) == len(serial.cells_dict["triangle"])
    assert int(words[words.index("POINTS") + 1]) >= len(serial.points)
    assert int(words[words.index("TIMES") + 1]) == len(checkpoint.read(run)["entry_t"])


# -- the formats, on one process -----------------------------------------------------------------

def _pieces_by_hand(out, states, parts, step=5):
    """A distributed checkpoint of ``states`` (k, 2N) split into ``parts`` (lists of dofs)."""
    N = states.shape[1] // 2
    for r, own in enumerate(parts):
        own = np.asarray(own)
        np.savez(os.path.join(out, checkpoint.piece_name(step, r)), natural=own,
                 states=np.concatenate([states[:, own], states[:, N + own]], axis=1))
    good = dict(times=np.array([0.5, 1.0]), dt_next=0.1, steps=step, rejected=0, error=0.5, newton_ratio=np.inf,
                ratio_age=0, front=np.zeros(0), edge=np.zeros(0), entry_t=np.zeros(0), entry_file=np.zeros(0, str),
                mass0=1.0, discharge=np.zeros(2), wall=1.0, format_version=2, stopped=False, pieces=len(parts),
                piece_step=step, dofs=N)
    np.savez(os.path.join(out, "checkpoint.npz"), **good)


def test_a_checkpoint_in_pieces_reads_back_in_the_whole_numbering(tmp_path):
    rng = np.random.default_rng(3)
    states = 1.0 + rng.random((2, 2 * 30))
    order = rng.permutation(30)
    _pieces_by_hand(str(tmp_path), states, [order[:11], order[11:]])
    assert np.array_equal(checkpoint.read(str(tmp_path))["states"], states)


@pytest.mark.parametrize("damage", ["missing", "gap", "foreign"])
def test_a_checkpoint_with_a_bad_piece_is_refused_naming_it(tmp_path, damage):
    states = 1.0 + np.random.default_rng(4).random((2, 2 * 20))
    parts = [np.arange(0, 8), np.arange(8, 20)]
    if damage == "gap":
        parts = [np.arange(0, 8), np.arange(9, 20)]
    _pieces_by_hand(str(tmp_path), states, parts)
    piece = os.path.join(str(tmp_path), checkpoint.piece_name(5, 1))
    if damage == "missing":
        os.unlink(piece)
    elif damage == "foreign":
        np.savez(piece, something=np.zeros(3))
    with pytest.raises(InputError) as err:
        checkpoint.read(str(tmp_path))
    assert (piece if damage != "gap" else "checkpoint.npz") in str(err.value)
    assert not checkpoint.recognised(str(tmp_path))


def test_a_pvtu_of_pieces_reads_back_as_the_whole_mesh(tmp_path):
    dom = rectangle(6.0, 4.0, 1.0, diagonals="checker")
    p, t = dom.mesh.p, dom.mesh.t
    h = 1.0 + p[0] * 0.1 + p[1] ** 2
    halves = [np.flatnonzero(p[0, t].mean(0) < 2.5), np.flatnonzero(p[0, t].mean(0) >= 2.5)]
    names = []
    for r, cells in enumerate(halves):
        nodes = np.unique(t[:, cells])
        local = np.full(p.shape[1], -1)
        local[nodes] = np.arange(len(nodes))
        m = meshio.Mesh(np.vstack([p[:, nodes], np.zeros(len(nodes))]).T, [("triangle", local[t[:, cells]].T)],
                        point_data={"h": h[nodes], "A": 0 * h[nodes], "node": nodes.astype(np.int64)},
                        cell_data={"cell": [cells.astype(np.int64)]})
        names.append(f"f_p{r:04d}.vtu")
        meshio.write(str(tmp_path / names[-1]), m, file_format="vtu")
    (tmp_path / "f.pvtu").write_text(_pvtu(names, m))
    merged = read_frame(str(tmp_path / "f.pvtu"))
    assert np.array_equal(merged.points[:, :2], p.T) and np.array_equal(merged.cells_dict["triangle"], t.T)
    assert np.array_equal(merged.point_data["h"], h)
    os.unlink(tmp_path / names[1])
    with pytest.raises(InputError, match="f_p0001.vtu"):
        read_frame(str(tmp_path / "f.pvtu"))
