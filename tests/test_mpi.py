"""One run on several MPI ranks (the petsc backend) gives the serial run's numbers.

The runs go through ``mpirun`` with the Python of an MPI environment (docs/parallel.md:
``.venv-mpi`` at the repository's root, or ``FEM_AVALANCHE_MPI_PYTHON``); without one these tests
are skipped. The solver's tolerances are tightened so that the answer does not depend on which
preconditioner (pyamg or hypre, on one rank or two) took the Krylov iterations: what is left to
compare is the discretization, which must be the same on any number of ranks.
"""
import fcntl
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fem_avalanche.errors import InputError
from fem_avalanche.files import LOCK
from fem_avalanche.runner import checkpoint
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.simulation import Simulation
from fem_avalanche.solver.petsc_options import parse_options

from conftest import call, small_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MPI_PYTHON = os.environ.get("FEM_AVALANCHE_MPI_PYTHON", os.path.join(ROOT, ".venv-mpi", "bin", "python"))
MPIRUN = shutil.which("mpirun")
needs_mpi = pytest.mark.skipif(not (MPIRUN and os.path.exists(MPI_PYTHON)),
                               reason="no MPI environment (.venv-mpi, docs/parallel.md)")

TIGHT = dict(krylov_rtol=1e-13, krylov_forcing=1e-13, newton_tol=1e-5)
CASES = {
    "periodic": dict(mesh=dict(Lx=40.0, Ly=12.0, dx=0.5), initial=dict(x_center=12.0, width=8.0, noise=0.05),
                     time=dict(t_end=1.5), output=dict(interval=0.75)),
    "chute": dict(mesh=dict(kind="file", file=os.path.join(ROOT, "meshes", "chute_small.msh")),
                  initial=dict(x_center=25.0, width=10.0), time=dict(t_end=1.5), output=dict(interval=0.75)),
}


def mpirun(n, *args, timeout=600, wait=True, grace=None, script=None, spin=True):
    """``mpirun -n n python -m fem_avalanche.cli ARGS`` in the MPI environment, on this checkout
    (``script``: a Python file run instead of the module, with ARGS); ``grace``: Open MPI's
    odls_base_sigkill_timeout (None: its default, 1 s; a job with a dead rank takes twice that to end);
    ``spin``: idle ranks poll (False: they yield their core, which 4 ranks on 2 cores need)."""
    cmd = [MPIRUN, *(["--allow-run-as-root"] if os.geteuid() == 0 else []), "--oversubscribe", "-n", str(n),
           MPI_PYTHON, *([str(script)] if script else ["-m", "fem_avalanche.cli"]), *args]
    env = {**os.environ, "PYTHONPATH": ROOT, "OMPI_MCA_mpi_yield_when_idle": "0" if spin else "1"}
    env.pop("OMPI_MCA_odls_base_sigkill_timeout", None)
    if grace is not None:
        env["OMPI_MCA_odls_base_sigkill_timeout"] = grace
    if not wait:
        return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)


def config(case, **extra):
    sections = {k: dict(v) for k, v in CASES[case].items()}
    sections["solver"] = dict(TIGHT)
    for k, v in extra.items():
        sections.setdefault(k, {}).update(v)
    return small_config(**sections)


def same_run(a, b, rtol=1e-10):
    """The checkpointed states, the step times and every diagnostic of runs a and b agree."""
    ca, cb = checkpoint.read(a), checkpoint.read(b)
    assert int(ca["steps"]) == int(cb["steps"])
    np.testing.assert_allclose(cb["times"], ca["times"], rtol=rtol, atol=0)
    for ua, ub in zip(ca["states"], cb["states"]):
        assert ua.shape == ub.shape
        assert np.abs(ub - ua).max() <= rtol * np.abs(ua).max()
    da, db = read_diagnostics(os.path.join(a, "diagnostics.csv")), read_diagnostics(os.path.join(b, "diagnostics.csv"))
    for k in da:
        if k in ("wall_seconds", "newton_iterations", "krylov_iterations", "residual"):
            continue  # the clock and the solvers' own work differ; what they computed may not
        scale = max(np.abs(da[k]).max(), 1e-300)
        assert np.abs(np.asarray(db[k]) - da[k]).max() <= max(rtol * scale, 1e-13), k


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The periodic case run serially (scipy), and on 1 and 2 ranks (petsc)."""
    root = tmp_path_factory.mktemp("mpi")
    cfg = config("periodic")
    path = root / "run.toml"
    path.write_text(cfg.to_toml())
    Simulation(cfg).run(str(root / "scipy"))
    out = {"scipy": str(root / "scipy"), "root": root, "config": str(path)}
    for n in (1, 2):
        done = mpirun(n, "run", str(path), "--out", str(root / f"petsc{n}"))
        assert done.returncode == 0, done.stderr
        out[n], out[f"stderr{n}"] = str(root / f"petsc{n}"), done.stderr
    return out


@needs_mpi
def test_one_and_two_ranks_repeat_the_serial_run(runs):
    same_run(runs["scipy"], runs[1])
    same_run(runs["scipy"], runs[2])
    d = read_diagnostics(os.path.join(runs[2], "diagnostics.csv"))
    assert np.abs(d["mass_drift"]).max() < 1e-13  # periodic: the mass is exact on two ranks too


WARNED = "warning: mpirun passes SIGTERM or Ctrl-C on to the ranks 1 s late"


@needs_mpi
def test_a_long_job_that_a_stop_could_kill_before_it_saves_is_warned(runs, tmp_path):
    """Open MPI passes a stop sent to mpirun on to the ranks 1 s late, and SIGKILLs them 1 s later:
    a run estimated (from its steps) to take over a minute is warned, once; the short runs of
    this module, which such a stop costs nothing, are not."""
    for n in (1, 2):
        assert WARNED not in runs[f"stderr{n}"]
    err = tmp_path / "err.txt"
    with open(err, "w") as f:
        env = {**os.environ, "PYTHONPATH": ROOT}
        env.pop("OMPI_MCA_odls_base_sigkill_timeout", None)
        job = subprocess.Popen([MPIRUN, *(["--allow-run-as-root"] if os.geteuid() == 0 else []), "--oversubscribe",
                                "-n", "2", MPI_PYTHON, "-m", "fem_avalanche.cli", "run", runs["config"], "--out",
                                str(tmp_path / "long"), "--set", "time.t_end=1000", "--set", "time.dt_max=0.001",
                                "--set", "time.dt_init=0.001", "--set", "output.interval=100"],
                               env=env, stdout=subprocess.DEVNULL, stderr=f, start_new_session=True)
        try:
            deadline = time.time() + 120
            while WARNED not in err.read_text() and job.poll() is None and time.time() < deadline:
                time.sleep(0.5)
        finally:
            if job.poll() is None:
                os.killpg(job.pid, signal.SIGKILL)
            job.wait()
    text = err.read_text()
    assert text.count(WARNED) == 1, text[-2000:]
    assert "--stop-file" in text and "OMPI_MCA_odls_base_sigkill_timeout=30" in text


@needs_mpi
def test_the_same_run_on_the_same_ranks_gives_the_same_bits(runs):
    """The partition (Scotch, seeded, one thread) and hypre are deterministic: nothing differs."""
    again = str(runs["root"] / "again2")
    done = mpirun(2, "run", runs["config"], "--out", again, "--set", "solver.newton_tol=0.1",
                  "--set", "solver.krylov_forcing=0.01", "--set", "solver.krylov_rtol=1e-9", "--set", "time.t_end=0.75")
    assert done.returncode == 0, done.stderr
    first = str(runs["root"] / "first2")
    done = mpirun(2, "run", runs["config"], "--out", first, "--set", "solver.newton_tol=0.1",
                  "--set", "solver.krylov_forcing=0.01", "--set", "solver.krylov_rtol=1e-9", "--set", "time.t_end=0.75")
    assert done.returncode == 0, done.stderr
    a, b = checkpoint.read(again), checkpoint.read(first)
    assert np.array_equal(a["states"], b["states"]) and np.array_equal(a["times"], b["times"])


@needs_mpi
@pytest.mark.parametrize("first,then", [(2, 1), (1, 2)])
def test_a_restart_on_another_rank_count_repeats_the_run(runs, first, then):
    out = str(runs["root"] / f"restart{first}{then}")
    done = mpirun(first, "run", runs["config"], "--out", out, "--set", "time.t_end=0.75")
    assert done.returncode == 0, done.stderr
    done = mpirun(then, "run", runs["config"], "--out", out, "--restart")
    assert done.returncode == 0, done.stderr
    same_run(runs["scipy"], out)
    main = np.load(os.path.join(out, "checkpoint.npz"))  # the distributed mesh's pieces: the old ones went
    left = sorted(f for f in os.listdir(out) if f.startswith("checkpoint_"))
    assert left == [checkpoint.piece_name(int(main["steps"]), r) for r in range(then)]


@needs_mpi
@pytest.mark.parametrize("setting,key", [('solver.petsc_options="-ksp_type nonsense"', "solver.petsc_options.ksp_type"),
                                         ('solver.petsc_options="-ksp_typo gmres"', "solver.petsc_options.ksp_typo"),
                                         ("solver.backend=scipy", "solver.backend = scipy")])
def test_a_bad_petsc_option_is_refused_before_the_run(runs, setting, key):
    out = runs["root"] / f"bad{len(setting)}"
    done = mpirun(2, "run", runs["config"], "--out", str(out), "--set", setting)
    assert done.returncode == 2
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and key in errors[0], done.stderr  # rank 0's line only
    assert not out.exists()


@needs_mpi
def test_an_mpi_run_writes_no_terminal_codes(runs, monkeypatch):
    """mpirun gives each rank a terminal, and numba's colorama reset used to end every MPI run's
    output with a stray ESC[0m; the package now turns numba's highlighting off (the variable is
    removed here, so that the run's own import sets it)."""
    monkeypatch.delenv("NUMBA_DISABLE_ERROR_MESSAGE_HIGHLIGHTING", raising=False)
    done = mpirun(2, "run", runs["config"], "--out", str(runs["root"] / "plain"), "--set", "time.t_end=0.2")
    assert done.returncode == 0, done.stderr
    assert "\x1b" not in done.stdout and "\x1b" not in done.stderr, repr(done.stdout[-200:])


@needs_mpi
def test_more_ranks_than_a_mesh_can_share_is_bad_input(runs):
    """2 ranks on a mesh of 8 nodes: refused before any step (exit 2, one line naming the ranks and
    the nodes), not a linear solve that fails on every step (exit 1)."""
    out = runs["root"] / "few"
    done = mpirun(2, "run", runs["config"], "--out", str(out), "--set", "mesh.Lx=4.0", "--set", "mesh.Ly=2.0",
                  "--set", "mesh.dx=1.0", "--set", "initial.x_center=2.0", "--set", "initial.width=2.0")
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "2 MPI ranks for a mesh of 8 nodes" in errors[0], done.stderr
    assert not out.exists()


# the command line with rank 1 late by SECONDS between reading its input and the run's lock, as a
# loaded machine makes it: meanwhile rank 0 writes its first files into --out
LATE_RANK = """
import contextlib, sys, time
from fem_avalanche import ranks
from fem_avalanche.cli import main
from fem_avalanche.runner import execution

lock = execution.run_lock

@contextlib.contextmanager
def late(out_dir):
    if ranks.rank() == 1:
        time.sleep(SECONDS)
    with lock(out_dir):
        yield

execution.run_lock = late
sys.exit(main(sys.argv[1:]))
"""


@needs_mpi
def test_a_late_rank_takes_the_decisions_of_rank_0(runs, tmp_path):
    """Only rank 0 checks --out: a late rank that looked itself would find rank 0's first files
    there, refuse alone and leave rank 0 waiting for it for ever."""
    script = tmp_path / "late.py"
    script.write_text(LATE_RANK.replace("SECONDS", "3"))
    out = str(tmp_path / "late")
    done = mpirun(2, "run", runs["config"], "--out", out, "--set", "time.t_end=0.1", script=script, timeout=120)
    assert done.returncode == 0, done.stderr
    assert float(checkpoint.read(out)["times"][-1]) == 0.1


ALONE_RANK = """
import sys
from fem_avalanche import ranks
from fem_avalanche.cli import main
from fem_avalanche.errors import InputError
from fem_avalanche.runner import execution

def alone(sim, out_dir, start):
    raise InputError("rank 1 stops alone")

if ranks.rank() == 1:
    execution._run = alone
ranks.LEAVE_WAIT = 3.0
sys.exit(main(sys.argv[1:]))
"""


@needs_mpi
def test_a_rank_that_stops_alone_ends_the_job_and_says_why(runs, tmp_path):
    """The class of the hang above: whatever makes one rank stop while the others wait for it in a
    collective, the job ends (MPI_Abort) and that rank's message reaches the user."""
    script = tmp_path / "alone.py"
    script.write_text(ALONE_RANK)
    done = mpirun(2, "run", runs["config"], "--out", str(tmp_path / "alone"), "--set", "time.t_end=1e6",
                  "--set", "output.interval=5e5", script=script, timeout=120)  # a hang: the timeout
    assert done.returncode != 0
    assert "error: rank 1 stops alone [MPI rank 1 stopped alone: ending the job]" in done.stderr, done.stderr


@needs_mpi
def test_a_directory_in_use_is_refused_on_every_rank(runs, tmp_path):
    """rank 0 holds the run's lock; when another run has it, every rank stops, not rank 0 alone."""
    out = tmp_path / "busy"
    out.mkdir()
    fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        done = mpirun(2, "run", runs["config"], "--out", str(out), timeout=120)
    finally:
        os.close(fd)
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "in use by another command" in errors[0], done.stderr


@needs_mpi
def test_sigterm_to_the_job_stops_every_rank_with_the_state_saved(runs):
    """Open MPI's mpirun passes the signal on ``grace`` seconds late, and SIGKILLs as long after."""
    out = str(runs["root"] / "term")
    job = mpirun(2, "run", runs["config"], "--out", out, "--set", "time.t_end=1e6", "--set", "output.interval=5e5",
                 wait=False, grace="10")
    diag = os.path.join(out, "diagnostics.csv")
    deadline = time.time() + 300
    while time.time() < deadline and not (os.path.exists(diag) and len(open(diag).readlines()) > 20):
        time.sleep(0.5)
    job.send_signal(signal.SIGTERM)
    _, err = job.communicate(timeout=120)
    assert job.returncode == 1, err
    assert "interrupted" in err and "continue with --restart" in err
    ck = checkpoint.read(out)
    steps = int(ck["steps"])
    assert steps > 20 and len(open(diag).readlines()) == steps + 1  # every accepted step, once
    # rank 0 wrote the stop's files before any rank left (mpirun ends the job at the first exit)
    assert os.path.exists(os.path.join(out, "stopped.pvtu")) and bool(ck["stopped"])
    assert not [n for n in os.listdir(out) if n.startswith(".tmp-")]
    assert call(["doctor", out]) == 0  # a serial process, without PETSc, checks the directory


@needs_mpi
@pytest.mark.parametrize("n", [1, 2])
def test_a_restart_after_a_stop_on_as_many_ranks_repeats_the_run_bit_for_bit(runs, n):
    """The stop's checkpoint holds every rank's values of the matrix PETSc's kept preconditioner
    came from: on as many ranks again the restart rebuilds it and ends with the uninterrupted run's
    bits (on one rank PETSc's matrix holds the solver's own array)."""
    default = ["--set", "solver.newton_tol=0.1", "--set", "solver.krylov_forcing=0.01", "--set",
               "solver.krylov_rtol=1e-9", "--set", "time.t_end=12.0", "--set", "output.interval=12.0"]
    whole = str(runs["root"] / f"whole{n}")
    done = mpirun(n, "run", runs["config"], "--out", whole, *default)
    assert done.returncode == 0, done.stderr
    total = len(open(os.path.join(whole, "diagnostics.csv")).readlines()) - 1
    out = str(runs["root"] / f"cut{n}")
    stop = str(runs["root"] / f"STOP{n}")
    job = mpirun(n, "run", runs["config"], "--out", out, *default, "--stop-file", stop, wait=False)
    diag, deadline = os.path.join(out, "diagnostics.csv"), time.time() + 300
    while time.time() < deadline and not (os.path.exists(diag) and len(open(diag).readlines()) > total // 4):
        time.sleep(0.05)
    open(stop, "w").close()  # at once, on every rank: a signal to mpirun reaches them late
    _, err = job.communicate(timeout=120)
    assert job.returncode == 1, err
    ck = checkpoint.read(out)
    pieces = [np.load(os.path.join(out, checkpoint.piece_name(int(ck["steps"]), r))) for r in range(n)]
    assert 0 < float(ck["times"][-1]) < 12.0 and all("pc_petsc_own" in p.files for p in pieces)
    done = mpirun(n, "run", runs["config"], "--out", out, "--restart", *default)
    assert done.returncode == 0, done.stderr
    a, b = checkpoint.read(whole), checkpoint.read(out)
    assert np.array_equal(a["states"], b["states"]) and np.array_equal(a["times"], b["times"])
    da, db = read_diagnostics(os.path.join(whole, "diagnostics.csv")), read_diagnostics(diag)
    assert np.array_equal(da["krylov_iterations"], db["krylov_iterations"])


@needs_mpi
def test_a_rank_that_dies_leaves_the_last_checkpoint_to_continue_from(runs):
    out = str(runs["root"] / "killed")
    job = mpirun(2, "run", runs["config"], "--out", out, "--set", "output.interval=0.25", wait=False)
    ck = os.path.join(out, "checkpoint.npz")
    deadline = time.time() + 300
    while time.time() < deadline and not (os.path.exists(ck) and float(np.load(ck)["times"][-1]) > 0):
        time.sleep(0.2)
    ranks = subprocess.run(["pgrep", "-P", str(job.pid)], capture_output=True, text=True).stdout.split()
    os.kill(int(ranks[-1]), signal.SIGKILL)
    job.communicate(timeout=120)
    assert job.returncode != 0  # mpirun ends the job; the exit status is the dead rank's
    t = float(np.load(ck)["times"][-1])
    assert 0 < t < 1.5
    assert call(["doctor", out]) == 0  # the exit status is mpirun's, so doctor says whether it can continue
    done = mpirun(1, "run", runs["config"], "--out", out, "--restart")
    assert done.returncode == 0, done.stderr
    assert float(np.load(ck)["times"][-1]) == 1.5


def test_petsc_options_are_read_as_on_petscs_command_line():
    assert parse_options("-ksp_type bcgs -ksp_monitor -pc_hypre_boomeramg_strong_threshold 0.5 -x -1e-3") == \
        {"ksp_type": "bcgs", "ksp_monitor": "", "pc_hypre_boomeramg_strong_threshold": "0.5", "x": "-1e-3"}
    assert parse_options("") == {}
    for bad in ("0.5", "-ksp_type a b", "- x"):
        with pytest.raises(InputError, match="solver.petsc_options"):
            parse_options(bad)


def test_the_petsc_backend_without_petsc4py_is_refused_naming_the_key(tmp_path):
    try:
        import petsc4py  # noqa: F401
        pytest.skip("petsc4py imports here")
    except Exception:
        pass
    path = tmp_path / "run.toml"
    path.write_text(config("periodic", solver=dict(backend="petsc")).to_toml())
    done = subprocess.run([sys.executable, "-m", "fem_avalanche.cli", "run", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and done.stderr.startswith("error: solver.backend = petsc")
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


LAUNCHER = f"{MPIRUN} {'--allow-run-as-root ' if os.geteuid() == 0 else ''}--oversubscribe -n {{ranks}}"


def _mpi_sweep(path, ranks, t_end=1.5):
    """The periodic case, two seeds, as a sweep whose members are MPI jobs of ``ranks`` ranks."""
    base = os.path.join(os.path.dirname(path), "base.toml")
    with open(base, "w") as f:
        f.write(config("periodic", time=dict(t_end=t_end)).to_toml())
    launch = f'ranks = {ranks}\nlauncher = "{LAUNCHER}"\npython = "{MPI_PYTHON}"\n' if ranks else ""
    with open(path, "w") as f:
        f.write(f'[sweep]\nkind = "run"\nbase = "base.toml"\n{launch}[vary]\n"initial.seed" = [1, 2]\n')
    return path


@needs_mpi
def test_a_sweep_of_mpi_members_gives_the_serial_sweeps_numbers(tmp_path, capsys):
    from test_sweep import summary

    serial, jobs = str(tmp_path / "serial"), str(tmp_path / "jobs")
    assert call(["sweep", _mpi_sweep(str(tmp_path / "s0.toml"), 0), "--out", serial, "--workers", "1"]) == 0
    assert call(["sweep", _mpi_sweep(str(tmp_path / "s2.toml"), 2), "--out", jobs, "--workers", "1"]) == 0
    a, b = summary(serial), summary(jobs)
    assert sorted(a) == sorted(b) and len(a) == 2
    for name in a:
        assert a[name]["status"] == b[name]["status"] == "ok"
        for key in ("front_speed", "mass_drift", "steps", "nodes"):
            assert b[name][key] == pytest.approx(a[name][key], rel=1e-9, abs=1e-13), (name, key)
        same_run(os.path.join(serial, "members", name), os.path.join(jobs, "members", name))
    assert os.path.exists(os.path.join(jobs, ".launch", f"{sorted(a)[0]}.log"))


@needs_mpi
def test_an_mpi_member_stopped_by_its_sweep_saves_its_state_and_continues(tmp_path):
    import threading

    from fem_avalanche.config import loader
    from fem_avalanche.study import launch

    path = _mpi_sweep(str(tmp_path / "s.toml"), 2)
    job = launch.settings({"ranks": 2, "launcher": LAUNCHER, "python": MPI_PYTHON}, str(tmp_path), path)
    cfg = loader.load(str(tmp_path / "base.toml"), {"time.t_end": 1000.0, "output.interval": 500.0})
    out, stop = str(tmp_path / "members" / "m"), str(tmp_path / "STOP")
    os.makedirs(out)

    def stop_after_some_steps():
        diag, deadline = os.path.join(out, "diagnostics.csv"), time.time() + 300
        while time.time() < deadline and not (os.path.exists(diag) and len(open(diag).readlines()) > 20):
            time.sleep(0.1)
        open(stop, "w").close()
    threading.Thread(target=stop_after_some_steps, daemon=True).start()
    with pytest.raises(launch.MemberStopped, match="its state saved"):
        launch.run(job, "m", cfg, out, str(tmp_path), stop)
    t = float(checkpoint.read(out)["times"][-1])
    assert 0 < t < 100.0
    os.unlink(stop)
    shorter = loader.load(str(tmp_path / "base.toml"), {"time.t_end": t + 0.5, "output.interval": 500.0})
    launch.run(job, "m", shorter, out, str(tmp_path), stop)  # continued from the stop, to t_end
    assert float(checkpoint.read(out)["times"][-1]) == t + 0.5
    open(stop, "w").close()
    with pytest.raises(launch.MemberStopped, match="not started"):  # not a refused input
        launch.run(job, "m", shorter, str(tmp_path / "members" / "n"), str(tmp_path), stop)
    assert not os.path.exists(tmp_path / "members" / "n")


@pytest.mark.parametrize("env, conf, grace", [
    ({}, None, None),  # not under Open MPI
    ({"OMPI_COMM_WORLD_SIZE": "2"}, None, 1.0),  # Open MPI's default
    ({"OMPI_COMM_WORLD_SIZE": "2", "OMPI_MCA_odls_base_sigkill_timeout": "90"}, "5", 90.0),  # the variable wins
    ({"OMPI_COMM_WORLD_SIZE": "2"}, "120", 120.0),  # the user's MCA file
    ({"OMPI_COMM_WORLD_SIZE": "2", "OMPI_MCA_odls_base_sigkill_timeout": "soon"}, None, 1.0),
])
def test_the_grace_after_a_stop_is_read_as_open_mpi_reads_it(monkeypatch, tmp_path, env, conf, grace):
    from fem_avalanche import ranks
    for var in ("OMPI_COMM_WORLD_SIZE", "OMPI_MCA_odls_base_sigkill_timeout", "OPAL_PREFIX"):
        monkeypatch.delenv(var, raising=False)
    for var, value in env.items():
        monkeypatch.setenv(var, value)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(ranks, "SYSTEM_MCA_FILE", str(tmp_path / "none.conf"))
    if conf is not None:
        (tmp_path / ".openmpi").mkdir()
        (tmp_path / ".openmpi" / "mca-params.conf").write_text(
            f"# a comment\nbtl = ^openib\nodls_base_sigkill_timeout = {conf}  # seconds\n")
    assert ranks.stop_grace() == grace
    warned = ranks.stop_warning()
    assert (warned is not None) == (grace is not None and grace < ranks.GRACE_NEEDED)
