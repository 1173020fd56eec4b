"""Convergence of a user's own config (``convergence CONFIG --study space|time``): the levels are
the runs they claim to be, the table's orders are the differences' ratios, BDF2 under the
tolerance scaling shows order 2, and bad input is refused before any run."""
import json
import math
import os

import numpy as np
import pytest
from pictures import check_picture

import fem_avalanche as fa
from fem_avalanche.cli import main
from fem_avalanche.study import refinement

from conftest import EXAMPLES

QUICKSTART = os.path.join(EXAMPLES, "quickstart.toml")
SMALL = ["mesh.Lx=60.0", "mesh.dx=1.0", "initial.x_center=15.0", "scheme.mass_h=lumped"]


def rows_of(st, quantity):
    return [r for r in st.rows if r["quantity"] == quantity]


def test_a_refined_rectangle_is_the_rectangle_of_half_the_size():
    """mesh.refine = 1 on a rectangle of dx = 1 gives the nodes of dx = 0.5 (the nested family the
    space study refines), and refining is refused on an adaptive mesh, naming the key."""
    coarse = fa.load_config(QUICKSTART, SMALL + ["mesh.refine=1"])
    fine = fa.load_config(QUICKSTART, SMALL + ["mesh.dx=0.5"])
    a, b = fa.meshing.from_settings(coarse.mesh), fa.meshing.from_settings(fine.mesh)
    assert a.nodes == b.nodes and a.ndof == b.ndof
    key = lambda p: np.lexsort(np.round(p, 9))
    assert np.allclose(a.mesh.p[:, key(a.mesh.p)], b.mesh.p[:, key(b.mesh.p)])
    with pytest.raises(fa.ConfigError, match="mesh.refine"):
        fa.load_config(QUICKSTART, ["mesh.refine=1", "adapt.enabled=true"])


def test_the_space_study_of_a_config_is_its_runs_on_nested_meshes(tmp_path, capsys):
    """Three levels into OUT/levels/, each the run at 1, 1/2, 1/4 of the mesh size: the middle one
    equals an independent run at mesh.dx = 0.5 (another mesh numbering) to solver tolerance; the
    differences, orders and Richardson limits are the values' own (recomputed here); a second call
    reads the finished levels instead of running them again; CSV and plot written."""
    sets = SMALL + ["time.t_end=2.0", "time.rtol=1e-5", "time.atol=1e-5"]
    out = str(tmp_path / "study")
    flags = [a for s in sets for a in ("--set", s)]
    assert main(["convergence", QUICKSTART, "--study", "space", "--out", out] + flags) == 0
    printed = capsys.readouterr()
    assert "each costs about" in printed.err  # the estimate, before the work
    with open(os.path.join(out, "levels", "space_2", refinement.RESULT)) as f:
        level = json.load(f)
    sim = fa.Simulation(fa.load_config(QUICKSTART, sets + ["mesh.dx=0.5"]))
    s = sim.run(str(tmp_path / "direct"))
    assert level["nodes"] == sim.domain.nodes
    assert abs(level["h_max"] / s.h_max - 1) < 1e-6 and abs(level["int A"] / float(sim.system.mass @ sim.A) - 1) < 1e-6
    results = [os.path.join(out, "levels", f"space_{k}", refinement.RESULT) for k in (1, 2, 4)]
    stamps = [os.path.getmtime(p) for p in results]
    st = fa.convergence("space", out, config=QUICKSTART, overrides=sets, overwrite=False)
    assert [os.path.getmtime(p) for p in results] == stamps  # read again, not run again
    for q in refinement.QUANTITIES:
        v = [r["value"] for r in rows_of(st, q)]
        d1, d2 = v[1] - v[0], v[2] - v[1]
        assert rows_of(st, q)[2]["diff"] == pytest.approx(d2)
        if d1 * d2 > 0:
            p = math.log(d1 / d2) / math.log(2)
            assert rows_of(st, q)[2]["order"] == pytest.approx(p)
            if p > 0:
                assert rows_of(st, q)[2]["richardson"] == pytest.approx(v[2] + d2 / (2**p - 1))
        else:  # not monotone: neither an order nor a limit is claimed
            assert np.isnan(rows_of(st, q)[2]["order"]) and np.isnan(rows_of(st, q)[2]["richardson"])
    assert [r["nodes"] for r in rows_of(st, "h_max")] == [305, 1089, 4097]
    check_picture(os.path.join(out, "convergence.png"), panels=1)


def test_the_time_study_of_a_config_shows_bdf2s_order_two(tmp_path):
    """Tolerances / k^3 and steps / k: the steps double per level on one mesh, and h_max and
    int A at t = 5 converge at order 2 (BDF2) at the finest levels (measured 1.86 and 1.91)."""
    st = fa.convergence("time", str(tmp_path / "time"), config=QUICKSTART, overrides=SMALL + ["time.t_end=5.0"],
                        levels=[1, 2, 4, 8, 16])
    rows = rows_of(st, "h_max")
    assert len({r["nodes"] for r in rows}) == 1
    steps = [r["steps"] for r in rows]
    assert all(1.6 < b / a for a, b in zip(steps, steps[1:]))
    for q in ("h_max", "int A"):
        assert 1.6 < rows_of(st, q)[-1]["order"] < 2.4, st.table()


def test_a_config_study_refuses_bad_input_before_any_run(tmp_path, capsys):
    out = str(tmp_path / "s")
    noisy = ["--set", "initial.noise=0.01"]
    for argv, culprit in ((["--study", "space"] + noisy, "initial.noise_length"),  # another field per mesh
                          (["--study", "self"], "--study"), (["--study", "space", "--mesh", "walled"], "--mesh"),
                          (["--study", "space", "--levels", "1,2,3"], "--levels"),
                          (["--study", "space", "--levels", "1,2"], "--levels"),
                          (["--study", "space", "--levels", "1,3,9"], "--levels")):  # not halvings
        assert main(["convergence", QUICKSTART, "--out", out] + argv) == 2, argv
        err = capsys.readouterr().err
        assert culprit in err and err.count("\n") == 1, err
    assert not os.path.exists(out)
    os.makedirs(out)
    open(os.path.join(out, "notes.txt"), "w").close()
    assert main(["convergence", QUICKSTART, "--study", "time", "--out", out]) == 2
    assert "notes.txt" in capsys.readouterr().err
    assert main(["convergence", "--study", "space", "--set", "time.t_end=1", "--out", out]) == 2


def test_a_level_run_of_another_config_is_refused_not_continued(tmp_path, capsys):
    """Changing the config between two calls into one directory (even a key a restart may change,
    as time.rtol) refuses the stale level, naming it and --force, instead of mixing two runs."""
    out = str(tmp_path / "s")
    sets = SMALL + ["time.t_end=0.5"]
    flags = [a for s in sets for a in ("--set", s)]
    assert main(["convergence", QUICKSTART, "--study", "time", "--levels", "1,2,4", "--out", out] + flags) == 0
    capsys.readouterr()
    argv = ["convergence", QUICKSTART, "--study", "time", "--levels", "1,2,4", "--out", out, *flags,
            "--set", "time.rtol=5e-3"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "time_1" in err and "time.rtol" in err and "--force" in err and err.count("\n") == 1, err
    assert main(argv + ["--force"]) == 0
