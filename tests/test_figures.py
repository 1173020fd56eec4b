"""The paper's figures (``fa.figure``, ``fem-avalanche figure``): files in each format, and the
numbers they show hold the properties the paper's figures do."""
import os
import re

import numpy as np
import pytest

import fem_avalanche as fa
from fem_avalanche.cli import main

from conftest import EXAMPLES

PNG = b"\x89PNG"


@pytest.fixture(scope="module")
def short_fig3(tmp_path_factory):
    """The Fig. 3 set-up shrunk (120 x 40, uniform dx = 1, to t = 20)."""
    out = str(tmp_path_factory.mktemp("fig3") / "run")
    sets = ["mesh.Lx=120.0", "mesh.Ly=40.0", "mesh.dx=1.0", "time.t_end=20.0", "output.interval=5.0",
            "initial.x_center=30.0", "scheme.mass_h=lumped", "scheme.mass_A=lumped", "scheme.reaction=nodal",
            "scheme.mobility=centroid"]
    fa.Simulation(fa.load_config(os.path.join(EXAMPLES, "fig3.toml"), sets)).run(out)
    return out


@pytest.mark.parametrize("ext", ["png", "pdf", "svg"])
def test_fig3_draws_three_times_of_a_run(short_fig3, tmp_path, ext):
    out = str(tmp_path / f"f3.{ext}")
    fig = fa.figure("fig3", out, run=short_fig3, times=[5.0, 10.0, 20.0])
    head = open(out, "rb").read(8)
    assert head.startswith({"png": PNG, "pdf": b"%PDF", "svg": b"<?xml"}[ext])
    means = [fig.numbers[f"t={t:g}"]["x0_mean"] for t in (5, 10, 20)]
    assert means[0] < means[1] < means[2]  # the front moved downhill


def test_fig3_refuses_what_it_cannot_draw(short_fig3, tmp_path, capsys):
    out = str(tmp_path / "f.png")
    many = ",".join(str(t) for t in range(1, 6002))
    for name, argv, culprit in (("fig3", ["--run", short_fig3, "--times", "500"], "--times"), ("fig3", [], "--run"),
                                ("fig3", ["--run", short_fig3, "--out", str(tmp_path / "f.jpg")], "--out"),
                                ("fig3", ["--run", short_fig3, "--times", many], "--times"),  # 6001 panels
                                ("fig3", ["--run", short_fig3, "--quick"], "--quick"),  # not ignored
                                ("fig1", ["--times", "20"], "--times"), ("fig1", ["--run", short_fig3], "--run")):
        args = ["figure", name, "--out", out] + argv if "--out" not in argv else ["figure", name] + argv
        assert main(args) == 2, argv
        err = capsys.readouterr().err
        assert culprit in err and err.count("\n") == 1, err
    assert not os.path.exists(out)
    assert main(["figure", "fig3", "--run", short_fig3, "--times", "20", "--out", out]) == 0
    assert main(["figure", "fig3", "--run", short_fig3, "--times", "20", "--out", out]) == 2  # exists
    assert "--force" in capsys.readouterr().err


def test_the_gallery_script_draws_every_picture_and_its_numbers_hold(tmp_path):
    """docs/figures.py --quick (the committed pictures' script, coarse): every picture made and
    under 300 KB; fig1 gives the paper's three speeds within 5%; fig2's lambda* grows with alpha
    and its q* lies where the paper's does; the Fig. 3 stand-in's front moves downhill."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("gallery", os.path.join(os.path.dirname(EXAMPLES), "docs",
                                                                          "figures.py"))
    gallery = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gallery)
    numbers = gallery.main(["--quick", "--out", str(tmp_path)])
    for name in ("fig1", "fig2", "fig3", "chute", "adaptive_mesh"):
        path = tmp_path / f"{name}.png"
        assert open(path, "rb").read(4) == PNG and os.path.getsize(path) < 300_000, name
    assert len(numbers["fig1"]) == 3
    for row in numbers["fig1"].values():
        assert abs(row["V"] / row["V_paper"] - 1) < 0.05, numbers["fig1"]
    lam = [numbers["fig2"][f"alpha={a:g}"]["lambda_star"] for a in (0.04, 0.08, 0.12)]
    assert np.all(np.diff(lam) > 0) and lam[1] > 0  # the instability strengthens with alpha
    assert 0.04 < numbers["fig2"]["alpha=0.08"]["q_star"] < 0.08
    x0 = [numbers["fig3"][f"t={t:g}"]["x0_mean"] for t in (20, 40, 60)]
    assert x0[0] < x0[1] < x0[2]


def test_a_figure_command_prints_its_numbers_for_a_reader(tmp_path, capsys):
    """fig1's speeds with four digits and, beside each, the paper's value and the difference from it,
    not a dict of 16-digit floats."""
    from fem_avalanche.cli.figures import shown

    assert shown({"V": 2.783206432949026, "V_paper": 2.72}) == "V = 2.783 (the paper: 2.72, +2.3%)"
    assert shown({"q_star": 0.028607316113192355, "lambda_star": 0.0004105}) == ("q_star = 0.02861,"
                                                                                " lambda_star = 0.0004105")
    assert shown(0.011989187818612681) == "0.01199" and shown("not in the scanned range") == "not in the scanned range"
    assert main(["figure", "fig1", "--quick", "--out", str(tmp_path / "f1.png")]) == 0
    printed = capsys.readouterr().out
    assert printed.count("(the paper: ") == 3 and "{" not in printed and not re.search(r"\d\.\d{8}", printed)
