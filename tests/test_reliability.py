"""Bad input is refused with exit 2 and one line naming it, before anything is touched; a stopped
run keeps every step it accepted; a directory is used by one run at a time."""
import fcntl
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import fem_avalanche as fa
from fem_avalanche.files import LOCK, MANIFEST
from fem_avalanche.runner import checkpoint
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.simulation import RunError, Simulation
from fem_avalanche.solver.timestep import TimeStepError

from conftest import MESHES, QUICK, TINY, call, small_config, snapshot


def _write(path, data: bytes):
    with open(path, "wb") as f:
        f.write(data)
    return str(path)


FIELD = lambda expr: ["--set", f'fields.phi="{expr}"']  # noqa: E731
BAD_RUN = [  # (extra arguments of `run q.toml --out R --force`, what the message must name)
    (["--set", "parameters.alpha=0.0"], "parameters.alpha"),
    (["--set", "parameters.alpha=-1.0"], "parameters.alpha"),
    (["--set", "initial.h0=-2.0"], "initial.h0"),
    (["--set", "initial.h0=1e300"], "initial.h0"),
    (["--set", "initial.dh=1e300"], "initial.dh"),
    (["--set", "parameters.alpha=1e300"], "parameters.alpha"),
    (["--set", "time.t_end=1e300", "--set", "output.interval=1e299"], "time.t_end"),  # steps, not frames
    (["--set", "mesh.dx=-0.5"], "mesh.dx"),
    (["--set", "parameters.gamma=1.0"], "parameters.gamma"),
    (["--set", "parameters.alpha='x'"], "parameters.alpha"),
    (["--set", "alpha=0.1"], "section.key=value"),
    (["--set", 'mesh.left="wall"'], "mesh.left and mesh.right"),
    (["--set", "mesh.dx=1e-4"], "mesh.dx"),
    (["--set", "mesh.dx=1e-12"], "mesh.dx"),
    (["--set", "mesh.dx=5e-324"], "mesh.dx"),
    (["--set", "mesh.dx=1000.0"], "mesh.dx"),
    (["--set", "initial.x_center=1e300"], "initial.x_center"),
    (["--set", "initial.seed=-1"], "initial.seed"),
    (["--set", "time.t_end=1e12"], "time.t_end"),
    (["--set", "output.interval=1e-8"], "output.interval"),
    (["--set", "analysis.lines=100000000"], "analysis.lines"),
    (FIELD("-x"), "fields.phi"),
    (FIELD("10**10**10"), "fields.phi"),
    (FIELD("9**9**9"), "fields.phi"),
    (FIELD("exp()"), "fields.phi"),
    (FIELD("clip(x, 1)"), "fields.phi"),
    (FIELD("1/0"), "fields.phi"),
    (FIELD("0.5 % 0"), "fields.phi"),
    (FIELD("2**1000000"), "fields.phi"),
    (FIELD("+".join(["x"] * 5000)), "fields.phi"),
    (FIELD("-" * 100000 + "x"), "fields.phi"),
    (FIELD("x and y"), "fields.phi"),
    (FIELD("where(x)"), "fields.phi"),
    (FIELD("where(x > 1, 0.5)"), "fields.phi"),
    (["--set", 'mesh.kind="file"', "--set", f'mesh.file="{os.path.join(MESHES, "missing.msh")}"'], "missing.msh"),
]


@pytest.mark.parametrize("extra, culprit", BAD_RUN, ids=[c + str(i) for i, (_, c) in enumerate(BAD_RUN)])
def test_bad_run_input_exits_2_and_leaves_the_old_run_untouched(extra, culprit, run_copy, capsys, monkeypatch):
    """Refused before a single step (the work is bounded, not the seconds)."""
    from fem_avalanche.solver.timestep import BDF2

    monkeypatch.setattr(BDF2, "step", lambda *a, **k: pytest.fail("a step was taken"))
    before = snapshot(run_copy)
    assert call(["run", QUICK, "--out", run_copy, "--force"] + TINY + extra) == 2
    err = capsys.readouterr().err
    assert culprit in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert snapshot(run_copy) == before


def test_bad_files_exit_2_naming_the_file(run_copy, tmp_path, capsys):
    cases = []
    binary = _write(tmp_path / "bin.toml", bytes(range(200, 256)) * 4)
    cases.append((["run", binary, "--out", str(tmp_path / "o1")], "bin.toml"))
    truncated = _write(tmp_path / "t.msh", open(os.path.join(MESHES, "chute_small.msh"), "rb").read()[:300])
    cases.append((["run", QUICK, "--out", str(tmp_path / "o2"), "--set", 'mesh.kind="file"',
                   "--set", f'mesh.file="{truncated}"'], "t.msh"))
    deep = _write(tmp_path / "deep.toml", b"[mesh]\nLx = " + b"[" * 5000 + b"]" * 5000 + b"\n")
    cases.append((["run", deep, "--out", str(tmp_path / "o3")], "deep.toml"))
    cases.append((["run", QUICK, "--out", str(tmp_path / "o4"), "--set", "mesh.Lx=" + "[" * 5000 + "]" * 5000],
                  "mesh.Lx"))
    for argv, culprit in cases:
        assert call(argv) == 2, argv
        err = capsys.readouterr().err
        assert culprit in err and err.count("\n") == 1 and "Traceback" not in err, err
    ck = os.path.join(run_copy, "checkpoint.npz")
    whole = open(ck, "rb").read()
    restart = ["run", QUICK, "--out", run_copy, "--restart"] + TINY + ["--set", "time.t_end=2.0"]
    for content in (b"", b"garbage", whole[:200]):
        _write(ck, content)
        assert call(restart) == 2
        err = capsys.readouterr().err
        assert "checkpoint.npz" in err and err.count("\n") == 1 and "allow_pickle" not in err, err
    _write(ck, whole)
    front = os.path.join(run_copy, "front.npz")
    good = open(front, "rb").read()
    for content in (b"garbage", good[:100]):
        _write(front, content)
        assert call(restart) == 2
        err = capsys.readouterr().err
        assert "front.npz" in err and err.count("\n") == 1 and "allow_pickle" not in err, err
    _write(front, good)
    os.unlink(ck)
    os.mkdir(ck)
    assert call(restart) == 2 and "checkpoint.npz" in capsys.readouterr().err


def test_bad_run_directories_for_analyze_and_render(run_copy, capsys):
    pvd = os.path.join(run_copy, "fields.pvd")
    good = open(pvd, "rb").read()
    _write(pvd, b"<VTKFile><Collection><DataSet timestep=")
    assert call(["analyze", run_copy]) == 2 and "fields.pvd" in capsys.readouterr().err
    _write(pvd, good)
    _write(os.path.join(run_copy, "fields_000001.vtu"), b"<?xml version='1.0'?><VTKFile>broken")
    assert call(["analyze", run_copy]) == 2 and "fields_000001.vtu" in capsys.readouterr().err
    os.unlink(os.path.join(run_copy, "fields_000002.vtu"))
    assert call(["render", run_copy]) == 2 and "fields_000002.vtu" in capsys.readouterr().err
    for t in ("-1", "nan"):
        assert call(["analyze", run_copy, "--threshold", t]) == 2 and "threshold" in capsys.readouterr().err


BAD_ARGS = [
    (["soliton", "--h0", "inf"], "--h0"), (["soliton", "--h0", "nan"], "--h0"), (["soliton", "--h0", "1e6"], "--h0"),
    (["soliton", "--h0", "2.285", "--x-min", "nan"], "--x-min"), (["soliton", "--h0", "2.285", "--dx", "nan"], "--dx"),
    (["soliton", "--h0", "2.285", "--dx", "1e-9"], "--dx"),
    (["soliton", "--h0", "2.285", "--dx", "1000"], "--dx"), (["soliton", "--h0", "2.285", "--dx", "4"], "--dx"),
    (["soliton", "--h0", "2.285", "--dx", "1e-3"], "--dx"),  # 150 000 nodes: the line's memory, refused
    (["soliton-family", "--h0-range", "2.1:2.3:3", "--dx", "0"], "--dx"),
    (["soliton-family", "--h0-range", "2.1:2.3:3", "--dx", "-1"], "--dx"),
    (["stability", "--m", "100", "--q", "0:inf:5"], "--q"),
    (["stability", "--m", "100", "--q", "0:0.3:1000000000"], "--q"),
    (["stability", "--m", "100", "--q", "0:1e6:5"], "--q"),  # waves far shorter than a grain
    (["convergence", "--study", "space", "--levels", "100000,200000"], "--levels"),
    (["mesh", "straight", "--size", "1e-3"], "--size"),
]


@pytest.mark.parametrize("argv, culprit", BAD_ARGS, ids=[" ".join(a) for a, _ in BAD_ARGS])
def test_bad_arguments_exit_2_naming_the_argument(argv, culprit, tmp_path, capsys, monkeypatch):
    """Refused before a single Newton solve or time step."""
    from fem_avalanche.onedim import steady
    from fem_avalanche.solver.timestep import BDF2

    monkeypatch.setattr(BDF2, "step", lambda *a, **k: pytest.fail("a step was taken"))
    monkeypatch.setattr(steady.SolitonProblem, "solve", lambda *a, **k: pytest.fail("a soliton was solved for"))
    out = str(tmp_path / ("x.msh" if argv[0] == "mesh" else "x"))
    assert call(argv + ["--out", out]) == 2
    err = capsys.readouterr().err
    assert culprit in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not os.path.exists(out)


def test_soliton_on_a_full_directory_does_not_suggest_restart(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    assert call(["soliton", "--h0", "2.285", "--out", str(tmp_path)]) == 2
    assert "--restart" not in capsys.readouterr().err


def test_force_removes_only_what_the_run_wrote(run_copy):
    mine = os.path.join(run_copy, "fields_mine.vtu")
    _write(mine, b"a user's file")
    assert call(["run", QUICK, "--out", run_copy, "--force"] + TINY) == 0
    assert open(mine, "rb").read() == b"a user's file"


def test_a_second_run_into_a_locked_directory_is_refused(run_copy, capsys):
    fd = os.open(os.path.join(run_copy, LOCK), os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, b"4242")
        before = snapshot(run_copy)
        assert call(["run", QUICK, "--out", run_copy, "--force"] + TINY) == 2
        err = capsys.readouterr().err
        assert "in use by another command (pid 4242)" in err
        assert snapshot(run_copy) == before
    finally:
        os.close(fd)
    assert call(["run", QUICK, "--out", run_copy, "--force"] + TINY) == 0  # free again


LINE_WRITERS = [["soliton", "--m", "60", "--dx", "0.5"], ["stability", "--m", "60", "--dx", "0.5", "--q", "0:0.1:3"],
                ["soliton-family", "--h0-range", "2.2:2.3:2", "--dx", "0.5"],
                ["stability-scan", "--alpha-range", "0.1:0.14:2", "--m", "60", "--dx", "0.5"],
                ["convergence", "--study", "space", "--levels", "4,8"]]


@pytest.mark.parametrize("argv", LINE_WRITERS, ids=[a[0] for a in LINE_WRITERS])
def test_every_command_that_writes_a_folder_takes_its_lock(argv, tmp_path, capsys, monkeypatch):
    """Two commands into one folder at once: the second is refused (exit 2, naming the holder's
    pid) before it computes anything, and the folder is left as it was; one that writes nothing
    into a new folder (a failure) leaves no folder."""
    from fem_avalanche.onedim import steady

    out = tmp_path / "o"
    out.mkdir()
    fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, b"4242")
        monkeypatch.setattr(steady.SolitonProblem, "solve", lambda *a, **k: pytest.fail("computed"))
        assert call(argv + ["--out", str(out)]) == 2
        assert "in use by another command (pid 4242)" in capsys.readouterr().err
        assert os.listdir(out) == [LOCK]
    finally:
        os.close(fd)
    if argv[0] == "soliton":
        def fails(*a, **k):
            raise steady.SolitonError("no soliton (injected)")
        monkeypatch.setattr(steady.SolitonProblem, "solve", fails)
        assert call(argv + ["--out", str(tmp_path / "new")]) == 1
        assert not (tmp_path / "new").exists()


def test_a_sweep_into_a_run_s_folder_is_refused(finished_run, tmp_path, capsys):
    """A sweep's members go into DIR/members: a folder that holds a run is not a sweep's."""
    path = tmp_path / "s.toml"
    path.write_text(f'[sweep]\nbase = "{QUICK}"\n[vary]\n"initial.seed" = [1, 2]\n')
    before = snapshot(finished_run)
    assert call(["sweep", str(path), "--out", finished_run]) == 2
    assert "holds a run" in capsys.readouterr().err
    assert snapshot(finished_run) == before


def test_restart_checks_its_files_and_t_end(run_copy, capsys):
    config_before = open(os.path.join(run_copy, "config.toml")).read()
    assert call(["run", QUICK, "--out", run_copy, "--restart"] + TINY + ["--set", "time.t_end=0.5"]) == 2
    assert "time.t_end" in capsys.readouterr().err
    assert open(os.path.join(run_copy, "config.toml")).read() == config_before
    os.unlink(os.path.join(run_copy, "fields_000001.vtu"))
    assert call(["run", QUICK, "--out", run_copy, "--restart"] + TINY + ["--set", "time.t_end=2.0"]) == 2
    assert "fields_000001.vtu" in capsys.readouterr().err
    os.unlink(os.path.join(run_copy, "diagnostics.csv"))
    _write(os.path.join(run_copy, "fields_000001.vtu"), b"")
    assert call(["run", QUICK, "--out", run_copy, "--restart"] + TINY + ["--set", "time.t_end=2.0"]) == 2
    assert "diagnostics.csv" in capsys.readouterr().err


def test_restart_with_a_new_output_interval_writes_every_frame(run_copy):
    assert call(["run", QUICK, "--out", run_copy, "--restart"] + TINY
                + ["--set", "time.t_end=2.0", "--set", "output.interval=0.25"]) == 0
    import xml.etree.ElementTree as ET
    times = [float(d.get("timestep")) for d in ET.parse(os.path.join(run_copy, "fields.pvd")).getroot().iter("DataSet")]
    assert times == [0.0, 0.5, 1.0, 1.25, 1.5, 1.75, 2.0]


# --- stops: the last accepted step is kept, and a restart from it repeats the uninterrupted run

def _cfg(t_end=3.0):
    return small_config(mesh=dict(Lx=40.0, Ly=2.0, dx=0.5), initial=dict(x_center=10.0, noise=0.02),
                        output=dict(interval=1.5), time=dict(t_end=t_end, rtol=1e-2, atol=1e-2),
                        solver=dict(linear="direct"))


def _signal_in_a_kernel():
    """What numba's dispatcher raises when SIGTERM's KeyboardInterrupt arrives inside a kernel."""
    try:
        raise KeyboardInterrupt("SIGTERM")
    except KeyboardInterrupt as stop:
        exc = SystemError("CPUDispatcher(<function transport_blocks>) returned a result with an exception set")
        exc.__cause__ = stop
        return exc


def _before_each_step(sim, action):
    """Call action(attempt) before each step sim's stepper attempts (counted from 1)."""
    step, calls = sim.stepper.step, []

    def wrapped(state, dt):
        calls.append(1)
        action(len(calls))
        return step(state, dt)
    sim.stepper.step = wrapped


@pytest.mark.parametrize("fault", [TimeStepError("time step fell below time.dt_min (injected)"), KeyboardInterrupt(),
                                   _signal_in_a_kernel()])
def test_a_stop_saves_the_last_accepted_step_and_a_restart_repeats_the_run(fault, tmp_path):
    Simulation(_cfg()).run(str(tmp_path / "full"))
    full = checkpoint.read(str(tmp_path / "full"))
    sim = Simulation(_cfg())

    def failing(attempt):
        if attempt > 40:  # mid-interval, after 40 accepted steps
            raise fault
    _before_each_step(sim, failing)
    with pytest.raises(RunError, match="continue with restart"):
        sim.run(str(tmp_path / "split"))
    ck = checkpoint.read(str(tmp_path / "split"))
    d = read_diagnostics(str(tmp_path / "split" / "diagnostics.csv"))
    assert int(ck["steps"]) == 40 == len(d["t"])  # every accepted step is in the checkpoint
    assert ck["times"][-1] == d["t"][-1] and 0 < d["t"][-1] < 3.0
    assert os.path.exists(tmp_path / "split" / "stopped.vtu")
    Simulation(_cfg()).run(str(tmp_path / "split"), restart=True)
    again = checkpoint.read(str(tmp_path / "split"))
    assert again["times"][-1] == full["times"][-1] == 3.0
    assert int(again["steps"]) == int(full["steps"])
    np.testing.assert_allclose(again["states"][-1], full["states"][-1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("signals", [1, 2])
def test_a_signal_during_a_step_stops_after_it_and_a_second_one_at_once(signals, tmp_path):
    """The run's loop is cooperative: one stop request (what the CLI's signal handler makes)
    lets the step finish and stops after it; a second one raises where it is."""
    from fem_avalanche.errors import request_stop

    sim = Simulation(_cfg())

    def signalled(attempt):
        if attempt == 41:
            for _ in range(signals):
                request_stop("SIGTERM")
    _before_each_step(sim, signalled)
    with pytest.raises(RunError, match="interrupted"):
        sim.run(str(tmp_path / "run"))
    ck = checkpoint.read(str(tmp_path / "run"))
    d = read_diagnostics(str(tmp_path / "run" / "diagnostics.csv"))
    assert int(ck["steps"]) == len(d["t"]) == (41 if signals == 1 else 40)
    Simulation(_cfg()).run(str(tmp_path / "run"), restart=True)
    Simulation(_cfg()).run(str(tmp_path / "full"))
    np.testing.assert_allclose(checkpoint.read(str(tmp_path / "run"))["states"][-1],
                               checkpoint.read(str(tmp_path / "full"))["states"][-1], rtol=0, atol=1e-12)


def test_a_stop_noted_after_the_last_step_stops_the_next_run(tmp_path):
    from fem_avalanche import errors

    with errors.cooperative_stop():
        errors.request_stop("SIGINT")  # too late for this region: it stays noted
    with pytest.raises(RunError, match="interrupted"):
        Simulation(_cfg()).run(str(tmp_path / "next"))
    assert int(checkpoint.read(str(tmp_path / "next"))["steps"]) == 0
    errors.check_stop()  # nothing is left noted


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, "stop file"])
def test_ctrl_c_on_the_command_line_exits_1_with_the_state_saved(tmp_path, sig):
    """Ctrl-C, SIGTERM (a batch system's stop, kill) and ``--stop-file`` (what an MPI job is stopped
    by at once): the run saves its last step, exit 1."""
    out, stop = str(tmp_path / "C"), str(tmp_path / "STOP")
    argv = [sys.executable, "-m", "fem_avalanche.cli", "run", QUICK, "--out", out, "--set", "time.t_end=200.0",
            "--stop-file", stop]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    diag = os.path.join(out, "diagnostics.csv")
    deadline = time.time() + 60
    while time.time() < deadline and not (os.path.exists(diag) and sum(1 for _ in open(diag)) > 20):
        time.sleep(0.2)
    if sig == "stop file":
        open(stop, "w").close()
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    assert "interrupted" in err and "Traceback" not in err and "--restart" in err
    ck = checkpoint.read(out)
    assert int(ck["steps"]) >= 20 and float(ck["times"][-1]) < 200.0


def test_a_stop_file_that_exists_before_the_run_is_refused(tmp_path, capsys):
    (tmp_path / "STOP").write_text("")
    assert call(["run", QUICK, "--out", str(tmp_path / "R"), "--stop-file", str(tmp_path / "STOP")] + TINY) == 2
    assert "--stop-file" in capsys.readouterr().err and not (tmp_path / "R").exists()


def test_force_never_writes_into_a_folder_of_other_files(tmp_path, capsys):
    """--force replaces a run's results only: in a folder that holds no run (here a user's
    config.toml and notes) it is refused, and nothing there changes; a config being run from
    DIR/config.toml into DIR is refused too (the run would replace it)."""
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "config.toml").write_text(open(QUICK).read() + "\n# my notes\n")
    (folder / "diagnostics.csv").write_text("mine\n")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert call(["run", QUICK, "--out", str(folder), "--force"] + TINY) == 2
    assert "no run of fem-avalanche" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert call(["run", str(folder / "config.toml"), "--out", str(folder), "--force"] + TINY) == 2
    assert "copy it out of --out" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert call(["soliton", "--m", "60", "--dx", "0.5", "--out", str(folder), "--force"]) == 2
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_force_keeps_the_old_results_when_the_new_computation_fails(tmp_path, capsys, monkeypatch):
    """The line commands check the directory, compute, and only then write (atomically): a forced
    rerun that fails (exit 1) leaves the earlier soliton.json and profile.csv as they were."""
    from fem_avalanche.onedim import line_tools
    from fem_avalanche.onedim.steady import SolitonError

    out = tmp_path / "sol"
    assert call(["soliton", "--m", "60", "--dx", "0.5", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def fails(*args, **kwargs):
        raise SolitonError("no soliton reached (injected)")

    monkeypatch.setattr(line_tools, "soliton", fails)
    assert call(["soliton", "--m", "50", "--dx", "0.5", "--out", str(out), "--force"]) == 1
    assert "injected" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_force_replaces_a_run_killed_before_its_first_frame(tmp_path):
    """A run killed right after it began holds its lock file, its manifest, config.toml and the
    header of diagnostics.csv, no frame yet: it is a run's directory, and --force replaces it."""
    from fem_avalanche.files import RUN_FILES, start_manifest

    out = tmp_path / "killed"
    out.mkdir()
    start_manifest(str(out), RUN_FILES)  # what the run writes first, in its lock
    for name in (".fem-avalanche.lock", "config.toml", "diagnostics.csv"):
        (out / name).write_text("")
    assert call(["run", QUICK, "--out", str(out), "--force"] + TINY) == 0
    assert (out / "fields.pvd").exists()


@pytest.mark.parametrize("t", ["1e300", "inf", "nan", "-5"])
def test_render_refuses_a_time_the_run_does_not_have(finished_run, capsys, t):
    before = snapshot(finished_run)
    assert call(["render", finished_run, "--times", t]) == 2
    err = capsys.readouterr().err
    assert "--times" in err and err.count("\n") == 1, err
    assert snapshot(finished_run) == before  # nothing drawn


def test_a_soliton_search_where_none_exists_ends_at_its_time_limit(tmp_path, capsys):
    out = str(tmp_path / "s")
    assert call(["soliton", "--delta0", "0.3", "--h0", "2.285", "--time-limit", "3", "--out", out]) == 1
    err = capsys.readouterr().err
    assert "time limit of 3 s" in err and "Traceback" not in err
    assert not os.path.exists(out)
    assert call(["soliton", "--h0", "2.285", "--time-limit", "-1", "--out", out]) == 2
    assert "--time-limit" in capsys.readouterr().err


@pytest.mark.parametrize("argv,reason", [
    (["soliton", "--m", "100", "--delta0", "0.01"], "parameter continuation stalled"),  # a fold
    (["soliton", "--m", "1e9", "--dx", "1"], "needs about"),  # the continuation in m: hours away
    (["soliton-family", "--m-range", "1e6:1e7:2"], "more than the 20000 a line may have"),
])
def test_a_soliton_search_where_none_is_reachable_stops_in_seconds(tmp_path, capsys, monkeypatch, argv, reason):
    """Not the time limit (600 s by default) but the searches' own bounds end these: a homotopy
    whose step falls below 1e-4 of the way, a continuation in m whose target is more steps away,
    at its pace, than it has left, or needs a line longer than any allowed. Exit 1, one line,
    nothing written, after a bounded number of Newton solves (35-55 here; the work is bounded,
    not the seconds, which a busy machine stretches)."""
    from fem_avalanche.onedim import steady

    solves, solve = [], steady.SolitonProblem.solve
    monkeypatch.setattr(steady.SolitonProblem, "solve", lambda self, *a, **k: solves.append(1) or solve(self, *a, **k))
    out = str(tmp_path / "s")
    assert call([*argv, "--out", out]) == 1
    assert len(solves) <= 200
    err = capsys.readouterr().err
    assert reason in err and "time limit" not in err and "Traceback" not in err
    assert not os.path.exists(out)


@pytest.mark.slow
def test_a_tolerance_below_the_lines_floor_ends_at_the_floor_not_in_memory(tmp_path, capsys, monkeypatch):
    """--tol 1e-8 (the lowest allowed) cannot be met at m = 102: the resolution stops with exit 1
    where refining stops helping, after a bounded number of Newton solves (40 here), instead of
    refining until memory runs out."""
    from fem_avalanche.onedim import steady

    solves, solve = [], steady.SolitonProblem.solve
    monkeypatch.setattr(steady.SolitonProblem, "solve", lambda self, *a, **k: solves.append(1) or solve(self, *a, **k))
    assert call(["stability", "--m", "102", "--alpha", "0.14", "--tol", "1e-8", "--out", str(tmp_path / "s")]) == 1
    assert len(solves) <= 200
    err = capsys.readouterr().err
    assert "did not reach the tolerance 1e-08" in err and not (tmp_path / "s").exists()


# the public calls given an argument of the wrong type: (call on a scratch directory d, the argument)
BAD_CALLS = [
    (lambda d: fa.run(5, d), "config"),
    (lambda d: fa.run(None, d), "config"),
    (lambda d: fa.run(QUICK, 5), "out_dir"),
    (lambda d: fa.run(QUICK, d, restart="no"), "restart"),
    (lambda d: fa.run(QUICK, d, overwrite=1), "overwrite"),
    (lambda d: fa.load_run(3), "run_dir"),
    (lambda d: fa.render(5), "run_dir"),
    (lambda d: fa.render(d, times="2,4"), "times"),
    (lambda d: fa.analyze(None), "run_dir"),
    (lambda d: fa.figure("fig1", 5), "out"),
    (lambda d: fa.figure("fig3", os.path.join(d, "f.png"), run=d, times="2,4"), "times"),
    (lambda d: fa.figure("fig1", os.path.join(d, "f.png"), quick="yes"), "quick"),
    (lambda d: fa.soliton(h0="abc"), "h0"),
    (lambda d: fa.stability(m=[102.0]), "m"),
    (lambda d: fa.soliton_family(dx="fine", h0s=[2.3, 2.4]), "dx"),
    (lambda d: fa.mesh("straight", os.path.join(d, "m.msh"), size="big"), "size"),
    (lambda d: fa.convergence(1), "study"),
    (lambda d: fa.sweep(3, d), "path"),
    (lambda d: fa.sweep(QUICK, d, workers=1.5), "workers"),
    (lambda d: fa.run(QUICK), "run"),  # a missing argument
]


@pytest.mark.parametrize("call_it, culprit", BAD_CALLS, ids=[c + str(i) for i, (_, c) in enumerate(BAD_CALLS)])
def test_the_api_refuses_an_argument_of_the_wrong_type_naming_it(call_it, culprit, tmp_path):
    """Each public call checks its arguments' types before anything else (an ArgumentError naming
    the argument, exit 2's kind), instead of an AttributeError or TypeError from deep inside; the
    directory it was given is left as it was."""
    from fem_avalanche.errors import ArgumentError

    d = str(tmp_path / "d")
    os.makedirs(d)
    with pytest.raises(ArgumentError) as info:
        call_it(d)
    assert culprit in str(info.value) and "\n" not in str(info.value)
    assert os.listdir(d) == []


def test_a_path_may_be_any_pathlike(tmp_path):
    """A path annotated str may be given as a pathlib.Path."""
    record = fa.run(QUICK, tmp_path / "r", TINY[1::2])  # TINY's "--set" values
    assert record.t == 1.0 and fa.load_run(tmp_path / "r").diagnostics["t"][-1] == 1.0


# a folder of a user's files that looks like a run by its file names: (the files, what --force says)
def _fake_pvd(folder):
    (folder / "fields.pvd").write_text('<?xml version="1.0"?>\n<VTKFile type="Collection"><Collection>'
                                       '<DataSet timestep="0" file="mine.vtu"/></Collection></VTKFile>\n')


LOOKALIKES = [
    ("a checkpoint.npz of someone else's", lambda f: (f / "checkpoint.npz").write_bytes(b"not ours"),
     "no run of fem-avalanche"),
    ("a hand-written fields.pvd listing mine.vtu", _fake_pvd, "no run of fem-avalanche"),
    ("a manifest of another program", lambda f: (f / MANIFEST).write_text('{"program": "other"}'),
     "no run of fem-avalanche"),
]


@pytest.mark.parametrize("what, plant, says", LOOKALIKES, ids=[w for w, _, _ in LOOKALIKES])
def test_force_trusts_no_file_name(tmp_path, capsys, what, plant, says):
    """A folder is a run only if it holds the manifest a run writes first (or, from before
    manifests, a checkpoint that reads as one of ours): a user's config.toml, diagnostics.csv,
    frames and pictures beside a file that only has a run's name are neither overwritten nor
    deleted; the command is refused (exit 2) saying why."""
    folder = tmp_path / "mine"
    folder.mkdir()
    for name in ("config.toml", "diagnostics.csv", "fields_000000.vtu", "front.png", "h.gif", "h_t0.png", "mine.vtu"):
        (folder / name).write_text(f"the user's {name}")
    plant(folder)
    before = snapshot(str(folder))
    assert call(["run", QUICK, "--out", str(folder), "--force"] + TINY) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1, err
    assert snapshot(str(folder)) == before


def test_force_removes_only_the_files_the_run_wrote_and_refuses_a_user_s_file_it_would_write(finished_run,
                                                                                              tmp_path, capsys):
    """In a real run's folder a user's own files stay; one with a name the new run writes (a
    frame) that the old run did not write is refused, named, and nothing changes."""
    import shutil

    run = str(tmp_path / "R")
    shutil.copytree(finished_run, run)
    with open(os.path.join(run, "notes.txt"), "w") as f:
        f.write("mine")
    assert call(["run", QUICK, "--out", run, "--force"] + TINY) == 0
    assert open(os.path.join(run, "notes.txt")).read() == "mine"
    with open(os.path.join(run, "fields_000099.vtu"), "w") as f:
        f.write("a user's frame")
    before = snapshot(run)
    assert call(["run", QUICK, "--out", run, "--force"] + TINY) == 2
    assert "fields_000099.vtu is not a file of the run there" in capsys.readouterr().err
    assert snapshot(run) == before


def test_a_mesh_larger_than_the_memory_this_process_may_use_is_refused_with_the_estimate(run_copy, capsys,
                                                                                       monkeypatch):
    """The quick start at mesh.dx = 0.01 (6 M nodes, about 17 GB at 3000 bytes a node) under a
    4 GB limit: refused before the mesh is made (exit 2, naming mesh.dx and the estimate), not a
    MemoryError half a minute later."""
    from fem_avalanche.meshing import domain

    monkeypatch.setattr(domain, "memory_limit", lambda: 4.0 * 2**30)
    before = snapshot(run_copy)
    assert call(["run", QUICK, "--out", run_copy, "--force", "--set", "mesh.dx=0.01"]) == 2
    err = capsys.readouterr().err
    assert "mesh.dx gives about 6" in err and "GB" in err and "may use 4 GB" in err, err
    assert snapshot(run_copy) == before


def test_a_result_s_files_are_written_as_one_unit(tmp_path, capsys, monkeypatch):
    """soliton.json and profile.csv on a disk that fills up while the second is written: neither is
    replaced (the earlier result stays whole), where one new file beside one old used to."""
    import errno

    from fem_avalanche import files

    out = tmp_path / "sol"
    assert call(["soliton", "--m", "60", "--dx", "0.5", "--out", str(out)]) == 0
    before = snapshot(str(out))
    writer = files._text_writer

    def filling(text):
        write = writer(text)

        def full(tmp):
            if tmp.endswith("profile.csv"):
                raise OSError(errno.ENOSPC, "No space left on device")
            write(tmp)
        return full
    monkeypatch.setattr(files, "_text_writer", filling)
    assert call(["soliton", "--m", "50", "--dx", "0.5", "--out", str(out), "--force"]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert snapshot(str(out)) == before and not [n for n in os.listdir(out) if n.startswith(".tmp-")]
