"""The checkpoint format: runs written by older code (tests/data/v1_runs, made by the code of
9f6d9da, format version 1) continue with this code to the very run made in one go; older
checkpoints are upgraded by one function; bad contents are refused naming the file and field."""
import os
import shutil
import sys

import numpy as np
import pytest

from fem_avalanche.config import loader
from fem_avalanche.runner import checkpoint
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.simulation import Simulation

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
sys.path.insert(0, DATA)
import make_v1_runs  # noqa: E402  (the sections the fixtures were made with)


@pytest.mark.parametrize("name, sections, adaptive", [("fixed", make_v1_runs.FIXED, False),
                                                   ("adaptive", make_v1_runs.ADAPTIVE, True)])
def test_a_run_written_by_older_code_continues_to_the_run_made_in_one_go(tmp_path, name, sections, adaptive):
    """The fixed run stopped at an output time (the restart repeats the rest to round-off); the
    adaptive AMG run stopped between outputs with its kept preconditioners and a mesh due (the
    restart repeats it: the same meshes, steps and solver counts, and the fields to 1e-4; not bit
    for bit since the transfer's weights for the mass defect were made independent of the element
    that locates a point on an old edge, which moved the older code's fields by about 1e-5)."""
    part = str(tmp_path / name)
    shutil.copytree(os.path.join(DATA, "v1_runs", name), part)
    cfg = loader.defaults().updated(**sections)
    Simulation(cfg).run(part, restart=True)
    whole = str(tmp_path / "whole")
    Simulation(cfg).run(whole)
    a, b = read_diagnostics(os.path.join(part, "diagnostics.csv")), read_diagnostics(os.path.join(whole,
                                                                                                  "diagnostics.csv"))
    for key in ("step", "nodes", "newton_iterations", "krylov_iterations"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    ua, ub = checkpoint.read(part)["states"], checkpoint.read(whole)["states"]
    if adaptive:  # the meshes and counts exactly; the rest to the change of the transfer (docstring)
        np.testing.assert_allclose(a["t"], b["t"], rtol=1e-6)
        assert np.abs(ua - ub).max() <= 1e-4 * np.abs(ub).max()
        np.testing.assert_allclose(a["h_max"], b["h_max"], rtol=1e-4)
    else:
        assert np.abs(ua - ub).max() <= 1e-12 * np.abs(ub).max()
        np.testing.assert_allclose(a["t"], b["t"], rtol=1e-13)


def _tampered(tmp_path, change):
    """A copy of the fixed v1 run whose checkpoint's arrays went through ``change``."""
    run = str(tmp_path / "run")
    shutil.copytree(os.path.join(DATA, "v1_runs", "fixed"), run)
    with np.load(os.path.join(run, "checkpoint.npz")) as z:
        ck = {k: z[k] for k in z.files}
    change(ck)
    np.savez(os.path.join(run, "checkpoint.npz"), **ck)
    return run


def test_upgrade_gives_an_older_checkpoint_what_it_lacks_and_a_new_one_carries_its_version(tmp_path):
    """A version-1 checkpoint without the arrays added since (as the earliest ones were written)
    reads as one with the values those runs had; one written now carries format_version."""
    from fem_avalanche.runner import checkpoint

    dropped = ("newton_ratio", "ratio_age", "edge", "discharge", "stopped")
    run = _tampered(tmp_path, lambda ck: [ck.pop(k) for k in dropped])
    ck = checkpoint.read(run)
    assert int(ck["format_version"]) == checkpoint.VERSION == 2
    assert (float(ck["newton_ratio"]), int(ck["ratio_age"]), ck["edge"].size, bool(ck["stopped"])) == (np.inf, 0, 0,
                                                                                                     False)
    np.testing.assert_array_equal(ck["discharge"], [0.0, 0.0])
    cfg = loader.defaults().updated(**make_v1_runs.FIXED)
    Simulation(cfg).run(run, restart=True)  # it continues
    with np.load(os.path.join(run, "checkpoint.npz")) as z:
        assert int(z["format_version"]) == 2 and set(dropped) <= set(z.files)


@pytest.mark.parametrize("change, field", [
    (lambda ck: ck.update(format_version=np.asarray(3)), "format 3"),
    (lambda ck: ck["states"].__setitem__((-1, 4), np.nan), "states"),
    (lambda ck: ck["states"].__setitem__((-1, 0), -0.1), "negative h"),
    (lambda ck: ck.update(dt_next=np.asarray(-0.01)), "dt_next"),
    (lambda ck: ck.update(times=ck["times"][::-1].copy()), "times"),
    (lambda ck: ck.update(steps=np.asarray(-3)), "steps"),
    (lambda ck: ck.update(steps=np.asarray(1.5)), "steps")])
def test_a_checkpoint_with_unsound_contents_is_refused_naming_the_file_and_field(tmp_path, change, field):
    """NaN or negative h, a step that is not positive, times that run backwards, a count that is
    not one, a newer format: exit 2's InputError naming the file and the array, before anything
    in the run directory is touched."""
    from fem_avalanche.errors import InputError

    from conftest import snapshot

    run = _tampered(tmp_path, change)
    before = snapshot(run)
    with pytest.raises(InputError, match=field) as info:
        Simulation(loader.defaults().updated(**make_v1_runs.FIXED)).run(run, restart=True)
    assert "checkpoint.npz" in str(info.value)
    assert snapshot(run) == before


def test_the_loop_refuses_observers_out_of_their_declared_order():
    """The diagnostics read the front's record of the same step: they must come after it."""
    from fem_avalanche.runner.loop import TimeLoop

    sim = Simulation(loader.defaults().updated(**make_v1_runs.FIXED))
    rec = sim.records("unused", None)
    TimeLoop(sim.disc, rec.observers())  # the declared order
    with pytest.raises(ValueError, match="Diagnostics reads the record of FrontRecord"):
        TimeLoop(sim.disc, [rec.diagnostics, rec.front])
    with pytest.raises(ValueError, match="Checkpoints"):
        TimeLoop(sim.disc, [rec.front, rec.checkpoints, rec.series])
