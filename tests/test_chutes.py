"""Chutes (issue 7): the mesh library and its tags, mass balance through open boundaries,
a straight front between walls, a varying inclination, and an avalanche that runs out and stops."""
import dataclasses
import glob
import os

import meshio
import numpy as np
import pytest

from fem_avalanche.cli import main
from fem_avalanche.config import fields
from fem_avalanche.config.settings import SchemeSettings
from fem_avalanche.meshing import chutes
from fem_avalanche.meshing import domain as mesh
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.simulation import Simulation

from conftest import EXAMPLES, MESHES, small_config

L = 120.0


def _on_line(p, a, b, tol=1e-6):
    """Points p (2, n) on the segment a-b."""
    a, b = np.asarray(a, float)[:, None], np.asarray(b, float)[:, None]
    d = b - a
    s = ((p - a) * d).sum(0) / (d * d).sum()
    return (np.abs(d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0])) / np.hypot(*d[:, 0]) < tol) & (s > -tol) & (s < 1 + tol)


@pytest.mark.parametrize("name", list(chutes.CHUTES))
def test_shipped_chute_meshes_have_the_promised_tags(name):
    dom = chutes.load(os.path.join(MESHES, f"chute_{name}.msh"), name)
    d = chutes.CHUTES[name]
    p = dom.mesh.p
    inflow, outflow, wall = (p[:, dom.boundary_nodes(t)] for t in ("inflow", "outflow", "wall"))
    assert np.allclose(inflow[0], 0.0) and np.allclose(outflow[0], L)
    assert dom.periodic == "" and len(dom.boundaries["wall"]) > 0
    # walls are where the documentation puts them
    W = d["W"]
    if name in ("straight", "cylinder", "wedge"):
        on_banks = np.isclose(wall[1], 0) | np.isclose(wall[1], W)
        rest = wall[:, ~on_banks]
        if name == "straight":
            assert rest.shape[1] == 0
        elif name == "cylinder":
            assert rest.shape[1] > 20 and np.allclose(np.hypot(rest[0] - d["xo"], rest[1] - W / 2), d["r"], atol=1e-9)
            mid = (dom.mesh.p[:, dom.mesh.facets] - np.array([[d["xo"]], [W / 2]])[:, :, None]).mean(1)
            near = np.hypot(*mid) < d["r"] + 1
            assert np.linalg.norm(np.diff(p[:, dom.mesh.facets[:, near]], axis=1), axis=0).mean() < 1.0  # refined
        else:
            tip, lo, hi = (d["xo"], W / 2), (d["xo"] + d["d"], W / 2 - d["b"]), (d["xo"] + d["d"], W / 2 + d["b"])
            assert np.all(_on_line(rest, tip, lo) | _on_line(rest, lo, hi) | _on_line(rest, hi, tip))
    elif name == "converging":
        c, x1, x2 = d["c"], d["x1"], d["x2"]
        y_low = np.interp(wall[0], [0, x1, x2, L], [0, 0, c, c])
        assert np.allclose(np.minimum(np.abs(wall[1] - y_low), np.abs(wall[1] - (W - y_low))), 0, atol=1e-9)
    else:  # curved banks: a spline through points of a sin(2 pi x / wavelength)
        bank = d["a"] * np.sin(2 * np.pi * wall[0] / d["wavelength"])
        assert np.min(np.abs(wall[1] - bank), initial=np.inf) < 1e-9
        assert np.allclose(np.minimum(np.abs(wall[1] - bank), np.abs(wall[1] - W - bank)), 0, atol=0.02)


def test_chute_with_a_missing_tag_or_wrong_elements_is_refused(tmp_path):
    path = str(tmp_path / "no_outflow.msh")
    mesh.gmsh_rectangle(10.0, 4.0, 1.0, path=path, left="inflow", right="wall", bottom="wall", top="wall")
    with pytest.raises(mesh.MeshError, match=r"lacks the boundary tag\(s\) \['outflow'\]"):
        chutes.load(path)
    quads = str(tmp_path / "quads.msh")
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    meshio.write(quads, meshio.Mesh(square, [("quad", [[0, 1, 2, 3]])]),
                 file_format="gmsh22", binary=False)
    with pytest.raises(mesh.MeshError, match="no linear triangles"):
        chutes.load(quads)


def test_mesh_command_builds_a_chute_with_changed_dimensions(tmp_path, capsys):
    out = str(tmp_path / "c.msh")
    assert main(["mesh", "cylinder", "--size", "3", "--set", "L=60", "--set", "xo=30", "--out", out]) == 0
    dom = chutes.load(out)
    assert np.isclose(dom.mesh.p[0].max(), 60.0)
    assert main(["mesh", "cylinder", "--out", out]) == 2  # exists
    assert "exists" in capsys.readouterr().err
    assert main(["mesh", "cylinder", "--set", "r=25", "--out", str(tmp_path / "d.msh")]) == 2
    assert "must fit" in capsys.readouterr().err
    assert main(["mesh", "blob", "--out", str(tmp_path / "e.msh")]) == 2
    assert not os.path.exists(tmp_path / "d.msh") and not os.path.exists(tmp_path / "e.msh")


def _run(tmp_path, cfg, name="run"):
    out = str(tmp_path / name)
    summary = Simulation(cfg).run(out)
    return summary, read_diagnostics(os.path.join(out, "diagnostics.csv")), out


@pytest.mark.parametrize("linear", ["direct", "amg"])
def test_mass_balance_through_inflow_and_outflow(tmp_path, linear):
    """Open chute: the avalanche leaves through the outflow; mass - mass0 equals the integrated
    inflow - outflow to 1e-8 (relative), also with the Krylov solver; inflow holds h0 and A = 0."""
    cfg = small_config(mesh=dict(kind="file", file=os.path.join(MESHES, "chute_small.msh")),
                       initial=dict(x_center=25.0, width=10.0), time=dict(t_end=8.0),
                       solver=dict(linear=linear), output=dict(interval=8.0))
    summary, d, out = _run(tmp_path, cfg)
    assert summary.mass_drift < -0.05  # a real loss through the outflow ...
    assert np.abs(d["mass_balance"]).max() < 1e-8  # ... that the fluxes account for
    assert d["flux_out"].max() > 1.0
    m = meshio.read(sorted(glob.glob(os.path.join(out, "fields_*.vtu")))[-1])
    at_inflow = np.isclose(m.points[:, 0], 0.0)
    assert np.all(m.point_data["h"][at_inflow] == cfg.initial.h0) and np.all(m.point_data["A"][at_inflow] == 0.0)


def test_mass_is_conserved_between_walls(tmp_path):
    cfg = small_config(mesh=dict(kind="file", file=os.path.join(MESHES, "strip_walled.msh"), periodic="x"),
                       initial=dict(x_center=15.0, width=10.0), time=dict(t_end=6.0), output=dict(interval=6.0))
    summary, d, _ = _run(tmp_path, cfg)
    assert abs(summary.mass_drift) < 1e-10 and np.abs(d["mass_balance"]).max() < 1e-10
    assert np.all(d["flux_in"] == 0) and np.all(d["flux_out"] == 0)


@pytest.mark.parametrize("lumped", [True, False], ids=["lumped scheme", "default scheme"])
def test_front_between_walls_stays_straight_below_alpha_c(tmp_path, lumped):
    """An unstructured walled chute, alpha = 0.01 (below alpha_c): the front stays straight,
    at the walls too (its spread stays below a tenth of a cell, an eighth with the default rules
    on this mesh coarser than they were checked at, and does not grow)."""
    path = str(tmp_path / "chute.msh")
    chutes.build("straight", 1.5, path=path, L=60.0, W=20.0)
    cfg = small_config(mesh=dict(kind="file", file=path), parameters=dict(alpha=0.01),
                       initial=dict(x_center=20.0, width=20.0), time=dict(t_end=30.0, rtol=1e-2, atol=1e-2),
                       output=dict(interval=30.0),
                       scheme=dataclasses.asdict(SchemeSettings.lumped()) if lumped else {})
    summary, d, out = _run(tmp_path, cfg)
    x0 = np.load(os.path.join(out, "front.npz"))["x0"]
    spread = np.nanmax(x0, 1) - np.nanmin(x0, 1)
    assert np.all(np.isfinite(x0[-1])) and x0[-1].mean() > x0[0].mean() + 2.0  # it moved
    half = len(spread) // 2
    assert spread[half:].max() < (0.15 if lumped else 0.19) and spread[-1] <= 1.05 * spread[half]


def test_varying_inclination_fields_are_checked():
    coords = np.array([[0.0, 50.0, 100.0], [0.0, 1.0, 2.0]])
    v = fields.evaluate(dict(phi="0.5 - 0.002 * x", delta0=""), coords)
    assert list(v) == ["phi"] and np.allclose(v["phi"], [0.5, 0.4, 0.3])
    with pytest.raises(fields.FieldError, match=r"fields.phi .* must be finite and > 0 .* at \(100, 2\)"):
        fields.evaluate(dict(phi="0.5 - 0.005 * x"), coords)
    for bad, msg in (("x.__class__", "Attribute"), ("open(1)", "only the functions"), ("2 +", "cannot parse"),
                     ("exp(q)", "unknown name 'q'"), ("'a'", "not a number")):
        with pytest.raises(fields.FieldError, match=msg):
            fields.compile_expression(bad, "fields.delta0")


def test_bad_field_in_a_config_exits_2(tmp_path, capsys):
    quick = os.path.join(EXAMPLES, "quickstart.toml")
    assert main(["run", quick, "--out", str(tmp_path / "a"), "--set", 'fields.delta0="1 + z"']) == 2
    assert "fields.delta0: unknown name 'z'" in capsys.readouterr().err
    assert main(["run", quick, "--out", str(tmp_path / "b"), "--set", 'fields.phi="0.5 - 0.01 * x"']) == 2
    assert "fields.phi" in capsys.readouterr().err and not os.path.exists(tmp_path / "b")


def test_runout_example_stops(tmp_path):
    """examples/runout.toml: the avalanche enters the flattening zone (x > 70) and stops there:
    A -> 0 everywhere, nothing reaches the outflow, and the deposit no longer changes."""
    from fem_avalanche.config import loader as config
    cfg = config.load(os.path.join(EXAMPLES, "runout.toml"))
    summary, d, out = _run(tmp_path, cfg)
    assert summary.A_max < 1e-8 and d["flux_out"].max() < 1e-9  # only the exponential tail of A
    frames = sorted(glob.glob(os.path.join(out, "fields_*.vtu")))
    m = [meshio.read(f) for f in frames[-3:]]
    h = [f.point_data["h"] for f in m]
    assert np.abs(h[-1] - h[-2]).max() < 1e-5 and np.abs(h[-1] - h[0]).max() < 1e-4
    x = m[-1].points[:, 0]
    assert np.allclose(m[-1].point_data["phi"], 0.5 - 0.25 / (1 + np.exp(-(x - 70) / 4)))  # for ParaView
    front = x[h[-1] > cfg.initial.h0 + 0.1].max()
    assert 70.0 < front < 100.0  # the deposit reaches into the runout zone and ends before the outflow
    assert np.abs(d["mass_balance"]).max() < 1e-8


@pytest.mark.slow
def test_obstacle_example_splits_and_notches_the_front(tmp_path):
    """examples/obstacle.toml (about 2 min): the front passes the cylinder on both sides and,
    at t = 30, lags behind it (measured: 3.3 grains)."""
    from fem_avalanche.config import loader as config
    cfg = config.load(os.path.join(EXAMPLES, "obstacle.toml"))
    summary, d, out = _run(tmp_path, cfg)
    fr = np.load(os.path.join(out, "front.npz"))
    y, x0 = fr["y"], fr["x0"][-1]
    assert np.all(np.isfinite(x0)) and x0.mean() > 80.0  # past the cylinder (x = 55-65) on every line
    behind = np.abs(y - 20.0) < 2.0
    walls = (y < 5.0) | (y > 35.0)
    assert x0[walls].mean() - x0[behind].mean() > 1.5
    assert np.abs(d["mass_balance"]).max() < 1e-8
