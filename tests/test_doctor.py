"""``doctor DIR``: what a run or sweep directory holds and whether it can continue, and it
changes nothing (contents and times) whatever it finds."""
import fcntl
import os
import shutil

import pytest

from fem_avalanche.files import LOCK
from fem_avalanche.runner.simulation import RunError, Simulation

from conftest import QUICK, TINY, call, snapshot

STOP_AT = 12  # accepted steps before the stop (the tiny run takes about 20)


def untouched(d):
    """Every file's bytes and modification time, the lock file's included."""
    return {n: (snapshot(d).get(n), os.stat(os.path.join(d, n)).st_mtime_ns) for n in sorted(os.listdir(d))}


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """The tiny quick start stopped by a (cooperative) SIGTERM after STOP_AT steps."""
    from fem_avalanche.config import loader
    from fem_avalanche.errors import request_stop

    out = str(tmp_path_factory.mktemp("doctor") / "S")
    sim = Simulation(loader.load(QUICK, [a for a in TINY if a != "--set"]))
    step, calls = sim.stepper.step, []

    def stopping(state, dt):
        calls.append(1)
        if len(calls) == STOP_AT:
            request_stop("SIGTERM")
        return step(state, dt)
    sim.stepper.step = stopping
    with pytest.raises(RunError, match="interrupted"):
        sim.run(out)
    return out


def doctor(d, capsys):
    before = untouched(d)
    code = call(["doctor", d])
    assert untouched(d) == before
    return code, capsys.readouterr()


def test_a_finished_run_is_reported_with_how_to_go_on(finished_run, capsys):
    code, out = doctor(finished_run, capsys)
    assert code == 0 and "finished: at t = 1" in out.out and "--restart --set time.t_end=T" in out.out
    assert "fields.pvd: 3 frames, t = 0 .. 1" in out.out and out.err == ""


def test_a_stopped_run_can_continue_with_the_command_doctor_gives(stopped_run, tmp_path, capsys):
    d = str(tmp_path / "S")
    shutil.copytree(stopped_run, d)
    code, out = doctor(d, capsys)
    assert code == 0 and "saved when the run stopped" in out.out
    command = out.out.split("continue with fem-avalanche ")[1].split()
    assert command == ["run", os.path.join(d, "config.toml"), "--out", d, "--restart"]
    assert call(command) == 0
    assert call(["doctor", d]) == 0 and "finished: at t = 1" in capsys.readouterr().out


def _lose(name):
    def damage(d):
        os.unlink(os.path.join(d, name))
    return damage


def _truncate(name):
    def damage(d):
        path = os.path.join(d, name)
        data = open(path, "rb").read()
        with open(path, "wb") as f:
            f.write(data[: len(data) // 3])
    return damage


def _change_mesh(d):
    path = os.path.join(d, "config.toml")
    text = open(path).read()
    with open(path, "w") as f:
        f.write(text.replace("Lx = 20.0", "Lx = 30.0"))


DAMAGE = [(_lose("front.npz"), "front.npz"), (_lose("fields_000000.vtu"), "fields_000000.vtu"),
          (_truncate("checkpoint.npz"), "checkpoint.npz"), (_truncate("diagnostics.csv"), "diagnostics.csv"),
          (_change_mesh, "checkpoint.npz"), (_lose("checkpoint.npz"), "checkpoint.npz")]


@pytest.mark.parametrize("damage, culprit", DAMAGE, ids=[c + str(i) for i, (_, c) in enumerate(DAMAGE)])
def test_a_run_that_cannot_continue_exits_2_naming_why(stopped_run, tmp_path, capsys, damage, culprit):
    d = str(tmp_path / "S")
    shutil.copytree(stopped_run, d)
    damage(d)
    code, out = doctor(d, capsys)
    lines = out.err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "cannot continue" in lines[0] and culprit in lines[0], out.err


def test_a_run_still_writing_is_reported_not_touched(run_copy, capsys):
    fd = os.open(os.path.join(run_copy, LOCK), os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, b"4242")
        code, out = doctor(run_copy, capsys)
        assert code == 0 and "running: a run (pid 4242) is writing to it now" in out.out
    finally:
        os.close(fd)


def test_not_a_run_directory(tmp_path, capsys):
    assert call(["doctor", str(tmp_path / "none")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert call(["doctor", str(tmp_path)]) == 2
    assert "not a run directory (no config.toml)" in capsys.readouterr().err


def test_a_sweep_directory_lists_its_members(stopped_run, finished_run, tmp_path, capsys):
    members = tmp_path / "sweep" / "members"
    shutil.copytree(finished_run, members / "m0000_seed=0")
    (members / "m0000_seed=0" / "result.json").write_text('{"status": "ok"}')
    shutil.copytree(stopped_run, members / "m0001_seed=1")
    (members / "m0002_seed=2").mkdir()
    code, out = doctor(str(tmp_path / "sweep"), capsys)
    assert code == 0 and "a sweep of 3 members" in out.out
    assert "m0000_seed=0: finished" in out.out and "m0002_seed=2: not run" in out.out
    assert "m0001_seed=1: can continue: stopped at t = " in out.out
    os.unlink(members / "m0001_seed=1" / "front.npz")
    code, out = doctor(str(tmp_path / "sweep"), capsys)
    assert code == 2 and "1 member(s) cannot continue" in out.err and "front.npz" in out.out
