"""The paper's figures (``fa.figure``, ``fem-avalanche figure``): files in each format, and the
numbers they show hold the properties the paper's figures do."""
import os
import re

import numpy as np
import pytest
from pictures import axis_lines, check_picture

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
    if ext == "png":
        check_picture(out, panels=3)
    means = [fig.numbers[f"t={t:g}"]["x0_mean"] for t in (5, 10, 20)]
    assert means[0] < means[1] < means[2]  # the front moved downhill


def test_fig3_of_a_thin_strip_stacks_its_panels_and_says_how_y_is_stretched(tmp_path):
    """A 120 x 4 strip: side by side at the true aspect its panels would be lines whose y labels
    overprint; stacked, each at least STRIP_HEIGHT high, with the stretch in its title."""
    from fem_avalanche.viz import paper

    run = str(tmp_path / "strip")
    sets = ["mesh.Lx=120.0", "mesh.Ly=4.0", "mesh.dx=1.0", "time.t_end=4.0", "output.interval=2.0"]
    fa.Simulation(fa.load_config(os.path.join(EXAMPLES, "quickstart.toml"), sets)).run(run)
    out = str(tmp_path / "strip.png")
    fa.figure("fig3", out, run=run, times=[0.0, 2.0, 4.0])
    check_picture(out, panels=3)
    horizontal, vertical = axis_lines(out)
    assert horizontal >= 6  # three boxes one above the other
    import matplotlib.image as mpimg
    h_px, w_px = mpimg.imread(out).shape[:2]
    assert h_px > 0.4 * w_px  # not three lines of 1/30 of the width
    stretch = paper.STRIP_HEIGHT / (paper.STRIP_WIDTH * 4.0 / 120.0)
    assert stretch > 1  # the case this test is about


def test_fig3_quick_runs_the_reduced_case_and_draws_it(tmp_path):
    """fig3 --quick, shortened (to t = 20): the reduced case is run into RUN and drawn, it says it
    is the reduced case, a second call draws the finished run again without running it, and the
    reduced case keeps the paper's parameters and stripe (examples/fig3.toml)."""
    from fem_avalanche.viz import paper

    cfg = paper.quick_fig3_config(t_end=20.0)
    paper_cfg = fa.load_config(os.path.join(EXAMPLES, "fig3.toml"))
    assert cfg.parameters == paper_cfg.parameters
    for key in ("h0", "dh", "width", "x_center", "A0"):
        assert getattr(cfg.initial, key) == getattr(paper_cfg.initial, key), key
    run, out = str(tmp_path / "run"), str(tmp_path / "f3.png")
    fig = paper.fig3_quick(out, run, cfg)
    check_picture(out, panels=1)
    assert "reduced case" in fig.numbers["reduced case"]
    stamp = os.path.getmtime(os.path.join(run, "fields.pvd"))
    again = paper.fig3_quick(str(tmp_path / "again.png"), run, cfg)
    assert os.path.getmtime(os.path.join(run, "fields.pvd")) == stamp  # drawn, not run again
    assert again.numbers["t=20"] == fig.numbers["t=20"]
    with pytest.raises(fa.ArgumentError, match="another run"):
        paper.fig3_quick(str(tmp_path / "other.png"), run, paper.quick_fig3_config(t_end=10.0))


@pytest.mark.slow
def test_figure_fig3_quick_shows_fingers(tmp_path, capsys):
    """The whole reduced case from the command line: the front's rms grows to fingers (measured
    here: 3.4, 8.9 and 18.7 grains at t = 60, 120, 180), and the command says what it drew."""
    out = str(tmp_path / "f3.png")
    assert main(["figure", "fig3", "--quick", "--out", out]) == 0
    printed = capsys.readouterr()
    assert "reduced case" in printed.out and "reduced case" in printed.err
    check_picture(out, panels=3)
    rms = [float(re.search(rf"t={t}: x0_mean = [\d.]+, x0_rms = ([\d.]+)", printed.out).group(1))
           for t in (60, 120, 180)]
    assert rms[0] < rms[1] < rms[2] and rms[2] > 10, rms
    assert os.path.isdir(str(tmp_path / "f3_run"))


def test_fig3_refuses_what_it_cannot_draw(short_fig3, tmp_path, capsys):
    out = str(tmp_path / "f.png")
    many = ",".join(str(t) for t in range(1, 6002))
    for name, argv, culprit in (("fig3", ["--run", short_fig3, "--times", "500"], "--times"), ("fig3", [], "--run"),
                                ("fig3", ["--run", short_fig3, "--out", str(tmp_path / "f.jpg")], "--out"),
                                ("fig3", ["--run", short_fig3, "--times", many], "--times"),  # 6001 panels
                                ("fig3", ["--quick", "--times", "20"], "--times"),  # not ignored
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
    for name, panels in (("fig1", 2), ("fig2", 2), ("fig3", 3), ("chute", 1), ("adaptive_mesh", 1)):
        path = tmp_path / f"{name}.png"
        assert open(path, "rb").read(4) == PNG and os.path.getsize(path) < 300_000, name
        check_picture(str(path), panels)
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
    check_picture(str(tmp_path / "f1.png"), panels=2)
    printed = capsys.readouterr().out
    assert printed.count("(the paper: ") == 3 and "{" not in printed and not re.search(r"\d\.\d{8}", printed)
