"""Every command and its library call give the same answer to the same question (the command is
argument parsing plus the call), and a run's summary rebuilt from its files is the one it returned."""
import csv
import dataclasses
import json
import os

import numpy as np
import pytest

import fem_avalanche as fa
from fem_avalanche.cli import main

from conftest import EXAMPLES

QUICK = os.path.join(EXAMPLES, "quickstart.toml")
SHORT = {"time.t_end": 4.0, "output.interval": 2.0, "mesh.Lx": 60.0, "initial.x_center": 20.0}
FLAGS = [a for k, v in SHORT.items() for a in ("--set", f"{k}={v}")]
FIG3 = fa.Parameters()  # alpha 0.14, phi 0.5, delta0 1.16, beta -2


def _rows(path, drop=("wall_seconds", "seconds")):
    with open(path) as f:
        return [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)]


def _json(path):
    with open(path) as f:
        return json.load(f)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The short quick start, once from Python and once from the shell."""
    root = tmp_path_factory.mktemp("runs")
    py, sh = str(root / "py"), str(root / "sh")
    summary = fa.run(QUICK, py, SHORT)
    assert main(["run", QUICK, "--out", sh, *FLAGS]) == 0
    return summary, py, sh


def test_run(runs):
    summary, py, sh = runs
    assert _rows(os.path.join(py, "diagnostics.csv")) == _rows(os.path.join(sh, "diagnostics.csv"))
    assert summary.t == 4.0 and summary.steps == len(_rows(os.path.join(py, "diagnostics.csv")))


def test_load_run_rebuilds_the_summary_the_run_returned(runs):
    summary, py, _ = runs
    record = fa.load_run(py)
    again = record.summary()
    differ = {f.name for f in dataclasses.fields(summary) if getattr(summary, f.name) != getattr(again, f.name)}
    assert differ == {"mesh"}  # the run describes its mesh; the files give its node count
    assert [t for t, _ in record.frames] == [0.0, 2.0, 4.0]
    assert record.front["x0"].shape == (summary.steps + 1, len(record.front["y"]))  # the start and every step
    np.testing.assert_array_equal(record.diagnostics["t"][-1], summary.t)


def test_run_refuses_a_used_directory_as_the_command_does(runs, capsys):
    _, py, _ = runs
    with pytest.raises(fa.ArgumentError, match="not empty; use overwrite"):
        fa.run(QUICK, py, SHORT)
    assert main(["run", QUICK, "--out", py, *FLAGS]) == 2
    assert "not empty; use --force" in capsys.readouterr().err


def test_analyze(runs):
    _, py, sh = runs
    frames = fa.analyze(py)
    assert main(["analyze", sh]) == 0
    assert _rows(os.path.join(py, "front_frames.csv")) == _rows(os.path.join(sh, "front_frames.csv"))
    assert len(frames.rows) == 3 and frames.x0.shape == (3, len(frames.y))


def test_soliton(tmp_path):
    """The API answers the command's question: on h0 = 2.285 the large-m member (V ~ 4), not the
    small one a single Newton solve from the stripe finds (``find_soliton``, V ~ 1.6)."""
    rep = fa.soliton(FIG3, h0=2.285, dx=0.25)  # at 0.5 the large branch turns back spuriously
    rep.save(str(tmp_path / "py"))
    assert main(["soliton", "--h0", "2.285", "--dx", "0.25", "--out", str(tmp_path / "sh")]) == 0
    assert _json(tmp_path / "py" / "soliton.json") == _json(tmp_path / "sh" / "soliton.json")
    assert rep.branch == "large" and rep.members["small"] is not None
    assert rep.soliton.V > 2 * rep.members["small"].V > 2.0


def test_stability(tmp_path):
    qs = np.linspace(0.0, 0.06, 4)
    rep = fa.stability(FIG3, m=102.0, qs=qs, dx=0.5, x_min=-200.0)
    rep.save(str(tmp_path / "py"))
    assert main(["stability", "--m", "102", "--q", "0:0.06:4", "--dx", "0.5", "--x-min", "-200",
                 "--out", str(tmp_path / "sh")]) == 0
    assert _json(tmp_path / "py" / "stability.json") == _json(tmp_path / "sh" / "stability.json")
    assert _rows(tmp_path / "py" / "dispersion.csv") == _rows(tmp_path / "sh" / "dispersion.csv")


def test_soliton_family(tmp_path):
    fam = fa.soliton_family(FIG3, h0s=np.linspace(2.2, 2.3, 3), dx=0.5)
    fam.save(str(tmp_path / "py"))
    assert main(["soliton-family", "--h0-range", "2.2:2.3:3", "--dx", "0.5", "--out", str(tmp_path / "sh")]) == 0
    assert _rows(tmp_path / "py" / "family.csv") == _rows(tmp_path / "sh" / "family.csv")
    assert len(fam.solitons) == 3 and not fam.missing


def test_stability_scan(tmp_path, capsys):
    scan = fa.stability_scan(FIG3, alphas=[0.1, 0.14], m=102.0, qs=np.linspace(0, 0.06, 4), dx=0.5, x_min=-200.0)
    scan.save(str(tmp_path / "py"))
    assert main(["stability-scan", "--alpha-range", "0.1:0.14:2", "--q", "0:0.06:4", "--dx", "0.5",
                 "--x-min", "-200", "--out", str(tmp_path / "sh")]) == 0
    assert "None" not in capsys.readouterr().out  # a threshold outside the range is said in words
    assert _json(tmp_path / "py" / "scan.json") == _json(tmp_path / "sh" / "scan.json")
    assert _rows(tmp_path / "py" / "scan.csv") == _rows(tmp_path / "sh" / "scan.csv")


def test_convergence(tmp_path):
    st = fa.convergence("space", str(tmp_path / "py"), levels=[8, 16])
    assert main(["convergence", "--study", "space", "--levels", "8,16", "--out", str(tmp_path / "sh")]) == 0
    drop = ("seconds",)
    assert _rows(tmp_path / "py" / "convergence.csv", drop) == _rows(tmp_path / "sh" / "convergence.csv", drop)
    assert st.finest_orders()["L2_h"] > 1.5


def test_mesh(tmp_path):
    dom = fa.mesh("straight", str(tmp_path / "py.msh"), size=4.0)
    assert main(["mesh", "straight", "--size", "4", "--out", str(tmp_path / "sh.msh")]) == 0
    again = fa.meshing.load_mesh(str(tmp_path / "sh.msh"))
    np.testing.assert_array_equal(dom.mesh.p, again.mesh.p)
    np.testing.assert_array_equal(dom.mesh.t, again.mesh.t)
    with pytest.raises(fa.ArgumentError, match="use overwrite"):
        fa.mesh("straight", str(tmp_path / "py.msh"), size=4.0)


def test_render(runs):
    _, py, sh = runs
    done = fa.render(py, [4.0])
    assert main(["render", sh, "--times", "4"]) == 0
    assert [os.path.basename(p) for p in done.paths] == ["h_t4.png", "front.png"]
    assert all(os.path.getsize(os.path.join(sh, os.path.basename(p))) > 1000 for p in done.paths)


def test_sweep(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text('[sweep]\nkind = "soliton"\n[base]\ndx = 0.5\nm = 60.0\n[vary]\nalpha = [0.14]\n')
    done = fa.sweep(str(path), str(tmp_path / "py"), workers=1)
    assert main(["sweep", str(path), "--out", str(tmp_path / "sh"), "--workers", "1"]) == 0
    assert _rows(tmp_path / "py" / "summary.csv") == _rows(tmp_path / "sh" / "summary.csv")
    assert not done.failed and done.rows[0]["V"] == pytest.approx(fa.soliton(FIG3, m=60.0, dx=0.5).soliton.V)
