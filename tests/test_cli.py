"""The command line: a run writes a ParaView series; bad input exits 2 naming the problem."""
import os
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest

from fem_avalanche.cli import main

from conftest import EXAMPLES

TINY = ["--set", "mesh.Lx=20.0", "--set", "mesh.Ly=2.0", "--set", "mesh.dx=1.0", "--set", "time.t_end=1.0",
        "--set", "output.interval=0.5", "--set", "initial.x_center=5.0"]
QUICK = os.path.join(EXAMPLES, "quickstart.toml")


def test_run_writes_a_paraview_series(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert main(["run", QUICK, "--out", out] + TINY) == 0
    assert "done: t = 1" in capsys.readouterr().out
    root = ET.parse(os.path.join(out, "fields.pvd")).getroot()
    sets = root.findall("./Collection/DataSet")
    assert [float(s.get("timestep")) for s in sets] == [0.0, 0.5, 1.0]
    m = meshio.read(os.path.join(out, sets[-1].get("file")))
    assert set(m.point_data) >= {"h", "A"}
    # unfolded geometry: all nodes of the periodic rectangle, no element longer than a cell
    assert len(m.points) == 21 * 3
    tri = m.cells_dict["triangle"]
    span = np.ptp(m.points[tri][:, :, 0], axis=1)
    assert span.max() <= 1.0 + 1e-12
    # periodic images carry the same value
    left = np.isclose(m.points[:, 0], 0.0)
    right = np.isclose(m.points[:, 0], 20.0)
    order_l = np.argsort(m.points[left, 1])
    order_r = np.argsort(m.points[right, 1])
    np.testing.assert_array_equal(m.point_data["h"][left][order_l], m.point_data["h"][right][order_r])
    for name in ("diagnostics.csv", "config.toml", "checkpoint.npz"):
        assert os.path.exists(os.path.join(out, name))
    header = open(os.path.join(out, "diagnostics.csv")).readline().strip().split(",")
    for col in ("t", "dt", "mass", "h_max", "A_max", "centroid_x_mean", "centroid_x_rms",
                "newton_iterations", "krylov_iterations"):
        assert col in header


def test_the_summary_says_what_a_run_s_numbers_mean(tmp_path, capsys):
    """A closed domain: the mass drift and the front speed; an avalanche that died: when, and no
    speed; an open chute: the mass balance, which is what closes there."""
    assert main(["run", QUICK, "--out", str(tmp_path / "a")] + TINY) == 0
    out = capsys.readouterr().out
    assert "mass drift" in out and "front speed" in out
    assert main(["run", QUICK, "--out", str(tmp_path / "b"), "--set", "parameters.delta0=0.1"] + TINY
                + ["--set", "time.t_end=8.0"]) == 0
    out = capsys.readouterr().out
    assert "the avalanche stopped at t = " in out and "front speed" not in out
    chute = os.path.join(os.path.dirname(EXAMPLES), "meshes", "chute_small.msh")
    assert main(["run", QUICK, "--out", str(tmp_path / "c"), "--set", 'mesh.kind="file"', "--set",
                 f'mesh.file="{chute}"', "--set", "initial.x_center=25.0", "--set", "time.t_end=1.0",
                 "--set", "output.interval=1.0"]) == 0
    out = capsys.readouterr().out
    assert "mass balance" in out and "mass drift" not in out


def test_progress_line_gives_nodes_and_the_time_left_at_the_recent_rate():
    """A run that took 2 wall s per unit of t, then 1 s: the time left is read from the last
    Progress.WINDOW seconds, not from the start."""
    import io

    from fem_avalanche.cli.common import Progress, duration

    stream = io.StringIO()
    progress = Progress(stream, interval=0.0)
    row = dict(dt=0.1, step=0, newton_iterations=1, krylov_iterations=3, mass_drift=0.0, nodes=1234)
    wall = 0.0
    for k in range(1, 5001):  # t = 0.1 .. 500: 2 s per unit of t up to t = 50, then 1 s (450 s)
        wall += 0.2 if k <= 500 else 0.1
        progress(dict(row, t=0.1 * k, wall_seconds=wall, step=k), 1000.0)
    last = stream.getvalue().splitlines()[-1]
    assert "nodes=1234" in last
    # 500 units of t to go at 1 s each: the last 300 s saw only the faster part (from the
    # start it would read 1.1 s each, 9m10s)
    assert last.split("left=")[1] == "8m20s", last
    assert [duration(s) for s in (45, 725, 11220)] == ["45s", "12m05s", "3h07m"]
    progress(dict(row, t=1000.0, wall_seconds=wall + 500.0), 1000.0)
    assert "left=" not in stream.getvalue().splitlines()[-1]  # done: nothing left


# Bad config values and keys: tests/test_reliability.py (BAD_RUN).


def test_bad_config_files(tmp_path, capsys):
    assert main(["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[mesh]\nwidth = 3\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "mesh.width" in capsys.readouterr().err
    bad.write_text("[meshes]\nLx = 3\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "[meshes]" in capsys.readouterr().err


def test_never_overwrites_results_without_force(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", QUICK, "--out", str(out)] + TINY) == 0
    (out / "notes.txt").write_text("mine")
    earlier = (out / "fields.pvd").read_text()
    assert main(["run", QUICK, "--out", str(out)] + TINY) == 2
    assert "not empty" in capsys.readouterr().err
    assert (out / "fields.pvd").read_text() == earlier
    assert main(["run", QUICK, "--out", str(out), "--force"] + TINY) == 0
    assert (out / "notes.txt").read_text() == "mine"  # --force replaces only run outputs


def test_restart_refuses_a_different_run(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert main(["run", QUICK, "--out", out] + TINY) == 0
    assert main(["run", QUICK, "--out", out, "--restart"] + TINY + ["--set", "parameters.beta=2.0"]) == 2
    assert "parameters.beta" in capsys.readouterr().err
    assert main(["run", QUICK, "--out", str(tmp_path / "none"), "--restart"] + TINY) == 2
    assert main(["run", QUICK, "--out", out, "--restart"] + TINY + ["--set", "time.t_end=1.5"]) == 0


def test_restart_of_a_run_written_before_a_scheme_key_keeps_its_rule(tmp_path, capsys, monkeypatch):
    """A config.toml from before scheme.gauss_degree (or [scheme]) existed ran with the older rules
    (config.ADDED_KEYS), whatever today's default: a restart that would change them is refused
    and names the key; with the old value given it continues. The older value is set here to
    one that is not the default, so that the test tells the two apart."""
    from fem_avalanche.config import loader
    from fem_avalanche.config.settings import SchemeSettings

    old, default = 6, SchemeSettings().gauss_degree
    assert old != default
    monkeypatch.setitem(loader.ADDED_KEYS, "scheme", dict(loader.ADDED_KEYS["scheme"], gauss_degree=old))
    out = tmp_path / "run"
    assert main(["run", QUICK, "--out", str(out)] + TINY + ["--set", "time.t_end=0.5",
                                                           "--set", f"scheme.gauss_degree={old}"]) == 0
    saved = out / "config.toml"
    lines = saved.read_text().splitlines()
    saved.write_text("\n".join(ln for ln in lines if not ln.startswith("gauss_degree")) + "\n")
    capsys.readouterr()
    again = ["run", QUICK, "--out", str(out), "--restart"] + TINY
    assert main(again) == 2
    assert f"scheme.gauss_degree: {old} -> {default}" in capsys.readouterr().err
    assert main(again + ["--set", f"scheme.gauss_degree={old}"]) == 0
    # the degree of rules a scheme does not use is no difference
    from fem_avalanche.config.loader import Config
    lumped = Config().updated(scheme=dict(mass_h="lumped", mass_A="lumped", reaction="nodal", mobility="centroid"))
    assert lumped.updated(scheme=dict(gauss_degree=4)).restart_differences(lumped) == []
    assert Config().updated(scheme=dict(gauss_degree=4)).restart_differences(Config()) == [
        f"scheme.gauss_degree: 4 -> {default}"]


def test_a_failing_run_keeps_its_last_state(tmp_path, capsys):
    """Newton that can never converge drives dt below dt_min: exit 1, state saved, restartable."""
    out = str(tmp_path / "run")
    bad = ["--set", "solver.newton_max_iter=1", "--set", "solver.newton_tol=1e-300", "--set", "time.dt_min=1e-3"]
    assert main(["run", QUICK, "--out", out] + TINY + bad) == 1
    err = capsys.readouterr().err
    assert "dt_min" in err and "--restart" in err and "last Newton failure" in err
    assert os.path.exists(os.path.join(out, "checkpoint.npz"))
    assert main(["run", QUICK, "--out", out, "--restart"] + TINY) == 0


def test_soliton_command_writes_json_and_profile(tmp_path, capsys):
    import json

    out = tmp_path / "sol"
    # the small-m member: the large one on this deposit is beyond reach at dx = 0.5 (m > 246)
    assert main(["soliton", "--h0", "2.285", "--dx", "0.5", "--branch", "small", "--out", str(out)]) == 0
    info = json.loads((out / "soliton.json").read_text())
    for key in ("V", "m", "h0", "h_max", "alpha", "delta0", "beta", "phi", "dx", "residual"):
        assert key in info
    assert info["V"] > 0 and info["m"] > 0 and info["residual"] < 1e-8
    prof = np.genfromtxt(out / "profile.csv", delimiter=",", names=True)
    assert prof.dtype.names == ("x", "h", "A") and len(prof) > 100
    assert main(["soliton", "--h0", "2.285", "--dx", "0.5", "--out", str(out)]) == 2  # no overwrite


@pytest.mark.parametrize("args, message", [
    (["--h0", "-1"], "--h0"), (["--h0", "2", "--alpha", "0"], "parameters.alpha"),
    (["--h0", "2", "--dx", "0"], "--dx"), (["--m", "-5"], "--m must be > 0"),
])
def test_soliton_bad_input_exits_2(args, message, tmp_path, capsys):
    assert main(["soliton", "--out", str(tmp_path / "s")] + args) == 2
    assert message in capsys.readouterr().err


def test_soliton_family_command(tmp_path, capsys):
    out = tmp_path / "fam"
    assert main(["soliton-family", "--h0-range", "2.2:2.35:3", "--dx", "0.5", "--out", str(out)]) == 0
    fam = np.genfromtxt(out / "family.csv", delimiter=",", names=True)
    assert len(fam) == 3 and fam.dtype.names == ("h0", "m", "V", "h_max", "h_minus", "front_width", "V_m")
    order = np.argsort(fam["m"])
    assert np.all(np.diff(fam["V"][order]) > 0) and np.all(fam["V_m"] > 0)
    np.testing.assert_allclose(fam["h_minus"], fam["h0"], rtol=1e-6)
    assert np.all((fam["front_width"] > 0.5) & (fam["front_width"] < 20))
    assert (out / "family.png").stat().st_size > 10_000
    assert main(["soliton-family", "--h0-range", "2.2:2.1:3", "--out", str(tmp_path / "b")]) == 2
    assert "a < b" in capsys.readouterr().err


def test_convergence_command_writes_table_csv_and_plot(tmp_path, capsys):
    out = str(tmp_path / "cv")
    assert main(["convergence", "--study", "space", "--levels", "4,8,16", "--out", out]) == 0
    text = capsys.readouterr().out
    assert "finest pair: L2_h order" in text
    rows = np.genfromtxt(os.path.join(out, "convergence.csv"), delimiter=",", names=True)
    assert list(rows["size"]) == [2.0, 1.0, 0.5] and np.all(np.diff(rows["L2_h"]) < 0)
    assert os.path.getsize(os.path.join(out, "convergence.png")) > 1000
    # never overwritten without --force
    assert main(["convergence", "--study", "space", "--levels", "4,8", "--out", out]) == 2
    assert "not empty" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [
    (["--study", "space", "--levels", "8,x"], "--levels must be comma-separated"),
    (["--study", "space", "--levels", "16,8"], "increasing"),
    (["--study", "space", "--mesh", "unstructured", "--levels", "8,12"], "power of 2"),
    (["--study", "self", "--mesh", "walled"], "not self"),
])
def test_convergence_bad_input_exits_2(args, message, tmp_path, capsys):
    assert main(["convergence"] + args + ["--out", str(tmp_path / "cv")]) == 2
    assert message in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "cv")
