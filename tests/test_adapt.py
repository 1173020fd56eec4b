"""Adaptive meshes (adapt.py): conforming, non-obtuse, matched seams, tags kept; the transfer
keeps mass and A >= 0 and leaves a flat deposit alone; adaptive runs conserve mass with both
solvers and restart exactly."""
import csv
import dataclasses
import glob
import os
import signal
import subprocess
import sys
import time

import meshio
import numpy as np
import pytest

from fem_avalanche.config.settings import AdaptSettings, Initial, Parameters
from fem_avalanche.errors import InputError
from fem_avalanche.meshing import domain as M
from fem_avalanche.meshing.adapt import Adapter, element_sizes
from fem_avalanche.meshing.locate import locate
from fem_avalanche.meshing.transfer import transfer
from fem_avalanche.runner import checkpoint
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.sampling import sampling_matrix
from fem_avalanche.runner.simulation import RunError, Simulation
from fem_avalanche.solver.assembly import P1System
from fem_avalanche.viz import render

from conftest import MESHES, small_config

ADAPT = dict(enabled=True, dx_min=0.5, dx_max=2.0, buffer=3.0, interval=3)


def seam_nodes(dom, axis, value):
    p = dom.mesh.p
    return np.sort(p[1 - axis, np.isclose(p[axis], value)])


def check_mesh(dom, base):
    """Conforming (the only boundary facets lie on the bounding box or on base boundary facets),
    periodic images node for node, non-obtuse where the base is, grading of neighbours <= 2."""
    x0, x1, y0, y1 = base.bbox
    for axis, lo, hi in ((0, x0, x1), (1, y0, y1)):
        if "xy"[axis] in base.periodic:
            np.testing.assert_allclose(seam_nodes(dom, axis, lo), seam_nodes(dom, axis, hi), rtol=0, atol=1e-8)
    mesh = dom.mesh
    mid = mesh.p[:, mesh.facets[:, mesh.boundary_facets()]].mean(1)
    base_bf = base.mesh.p[:, base.mesh.facets[:, base.mesh.boundary_facets()]]
    a, b = base_bf[:, 0], base_bf[:, 1]
    ab = b - a
    s = np.clip(((mid[:, :, None] - a[:, None]) * ab[:, None]).sum(0) / (ab * ab).sum(0), 0, 1)
    dist = np.hypot(*(a[:, None] + s * ab[:, None] - mid[:, :, None])).min(1)
    assert dist.max() < 1e-9  # no hanging node makes an interior facet look like a boundary one
    qb, q = base.quality(), dom.quality()
    if abs(qb["min_angle"] - 45.0) < 1e-6 and abs(qb["max_angle"] - 90.0) < 1e-6:  # right isosceles:
        # so are all its children
        assert q["obtuse"] == 0
    else:  # an unstructured base: bisected transition elements may be obtuse, but angles stay bounded
        assert q["min_angle"] >= 0.5 * qb["min_angle"] and q["max_angle"] <= max(qb["max_angle"], 120.0) + 1e-6
    hT = element_sizes(mesh.p, mesh.t)
    f2t = mesh.f2t[:, mesh.f2t[1] >= 0]
    assert (np.maximum(hT[f2t[0]], hT[f2t[1]]) / np.minimum(hT[f2t[0]], hT[f2t[1]])).max() <= 2.0 + 1e-9


@pytest.mark.parametrize("sides", [{}, dict(bottom="wall", top="wall"),
                                   dict(left="inflow", right="outflow", bottom="wall", top="wall")])
def test_random_markings_keep_the_mesh_conforming_matched_and_non_obtuse(rng, sides):
    base = M.rectangle(24.0, 12.0, 2.0, **sides)
    ad = Adapter(base, AdaptSettings(**ADAPT))
    mesh = base.mesh
    for _ in range(3):
        mesh = ad.refine(mesh, rng.random(mesh.t.shape[1]) < 0.15)
        dom = ad.domain_of(mesh.p, mesh.t)  # raises if a seam does not match or a facet lost its tag
        check_mesh(dom, base)
        for tag in ("wall", "inflow", "outflow"):
            assert (len(dom.boundaries[tag]) > 0) == (tag in sides.values())
    assert dom.mesh.p.shape[1] > 2 * base.mesh.p.shape[1]


def test_gmsh_and_chute_meshes_keep_their_tags():
    gm = M.gmsh_rectangle(30.0, 12.0, 2.0, bottom="wall", top="wall")
    chute = M.load(os.path.join(MESHES, "chute_cylinder.msh"))
    for base in (gm, chute):
        ad = Adapter(base, AdaptSettings(**ADAPT))
        u = Initial(x_center=15.0, width=10.0)(base)
        dom = ad.adapted(base, u)
        check_mesh(dom, base)
        assert dom.mesh.p.shape[1] > 1.5 * base.mesh.p.shape[1]
        for tag, facets in base.boundaries.items():
            if len(facets):  # the tagged length is kept
                lb = np.hypot(*np.diff(base.mesh.p[:, base.mesh.facets[:, facets]], axis=1)[:, 0]).sum()
                e = dom.mesh.facets[:, dom.boundaries[tag]]
                assert np.hypot(*np.diff(dom.mesh.p[:, e], axis=1)[:, 0]).sum() == pytest.approx(lb, rel=1e-12)


def test_size_field_is_met_and_coarsening_follows_the_front():
    base = M.rectangle(80.0, 8.0, 4.0)
    s = AdaptSettings(**ADAPT)
    ad = Adapter(base, s)
    u = Initial(x_center=20.0, width=10.0)(base)
    dom = ad.adapted(base, u)
    dom = ad.adapted(dom, Initial(x_center=20.0, width=10.0)(dom))
    p, t = dom.mesh.p, dom.mesh.t
    hT, c = element_sizes(p, t), p[:, t].mean(1)
    edges = np.minimum(np.abs(c[0] - 15.0), np.abs(c[0] - 25.0))
    assert hT[edges < s.buffer].max() <= s.dx_min * 1.05  # fine at the stripe's edges
    assert hT[np.abs(c[0] - 60.0) < 5].min() >= 2.0  # coarse far away
    moved = ad.adapted(dom, Initial(x_center=50.0, width=10.0)(dom))  # the stripe has moved on
    c2, h2 = moved.mesh.p[:, moved.mesh.t].mean(1), element_sizes(moved.mesh.p, moved.mesh.t)
    assert h2[np.abs(c2[0] - 15.0) < 1].min() >= 2.0 and h2[np.abs(c2[0] - 45.0) < 1].max() <= 0.5 * 1.05


def test_an_adapted_mesh_is_the_refined_one_in_an_order_with_locality(monkeypatch):
    """adapted() renumbers the refined mesh (reverse Cuthill-McKee, elements by their first vertex): the
    same triangles, each element's vertices close in number, and the same order every time."""
    from fem_avalanche.meshing import adapt

    base = M.rectangle(80.0, 16.0, 4.0)
    u = Initial(x_center=20.0, width=10.0)(base)
    dom, again = (Adapter(base, AdaptSettings(**ADAPT)).adapted(base, u) for _ in range(2))
    monkeypatch.setattr(adapt, "renumbered", lambda mesh: (mesh.p, mesh.t, np.arange(mesh.p.shape[1])))
    raw = Adapter(base, AdaptSettings(**ADAPT)).adapted(base, u)

    def triangles(m):
        return {tuple(sorted(map(tuple, np.round(m.p[:, c].T, 12)))) for c in m.t.T}

    def span(m):  # the largest vertex number less the smallest, per element
        return m.t.max(0) - m.t.min(0)

    assert triangles(dom.mesh) == triangles(raw.mesh) and dom.mesh.t.shape == raw.mesh.t.shape
    n = dom.mesh.p.shape[1]
    assert np.median(span(raw.mesh)) > 0.2 * n  # refinement appends the new nodes: spread over the range
    assert span(dom.mesh).max() < 0.05 * n  # about the nodes across the strip
    assert np.array_equal(dom.mesh.p, again.mesh.p) and np.array_equal(dom.mesh.t, again.mesh.t)

    def dofs(d):  # a periodic dof may stand for either image of its node
        return sorted(map(tuple, np.round(np.mod(d.dof_coords.T, [80.0, 16.0]), 12)))

    assert dofs(dom) == dofs(raw)


def body_and_tip(dom, x_tip):
    """h: a gentle slope (0.1) over the fluidized layer x in [8, 52], and a steep step (slope up
    to 1) at x_tip; A = 1 on the layer, 0 outside."""
    x = dom.dof_coords[0]
    h = 2.0 + 0.1 * np.clip(x - 8.0, 0.0, 44.0) + (np.tanh(x_tip - x) + 1.0)
    return np.concatenate([h, np.where((x > 8.0) & (x < 52.0), 1.0, 0.0)])


def test_a_body_zone_takes_its_own_size_and_the_tip_the_finest():
    """adapt.body_dx: where only the body's criteria mark (the gentle slope), the cells are
    body_dx, not dx_min; within the buffer of what the finest zone's criteria mark (the step),
    dx_min. Distances are taken here by brute force, not by the adapter's size field. The tip
    moving on inside the body's zone is due for an adaptation."""
    base = M.rectangle(80.0, 8.0, 2.0)
    s = AdaptSettings(enabled=True, dx_min=0.25, dx_max=2.0, buffer=3.0, grad_h=0.5, grad_A=0.0,
                      body_dx=0.5, body_grad_h=0.05, body_grad_A=0.0)
    ad = Adapter(base, s)
    assert (ad.dx_fine, ad.dx_body) == (0.25, 0.5)
    dom = base
    for _ in range(3):
        dom = ad.adapted(dom, body_and_tip(dom, 20.0))
    core = ad.marked(dom, body_and_tip(dom, 20.0))
    fine_x, body_x = core[0, core[2] == 0.25], core[0, core[2] == 0.5]
    assert len(fine_x) and len(body_x) and set(np.unique(core[2])) == {0.25, 0.5}
    assert np.abs(fine_x - 20.0).max() < 1.5 and body_x.min() < 10.0 and body_x.max() > 50.0
    p, t = dom.mesh.p, dom.mesh.t
    hT, cx = element_sizes(p, t), p[0, t].mean(0)
    d_fine = np.abs(cx[:, None] - fine_x[None, :]).min(1)
    d_body = np.abs(cx[:, None] - body_x[None, :]).min(1)
    assert hT[d_fine < s.buffer - 0.5].max() <= 0.25 * 1.05
    body = (d_fine > s.buffer + (0.5 - 0.25) / s.grading + 1.0) & (d_body < s.buffer - 0.5)
    assert body.sum() > 100
    np.testing.assert_allclose(hT[body], 0.5, rtol=1e-9)
    assert hT[cx > 70.0].min() >= 2.0 * 0.95  # coarse on the static deposit
    # one zone at dx_min for both criteria: the body's cells are the finest too, at more nodes
    one = Adapter(base, dataclasses.replace(s, grad_h=0.05, body_dx=0.0))
    d1 = base
    for _ in range(3):
        d1 = one.adapted(d1, body_and_tip(d1, 20.0))
    c1 = d1.mesh.p[0, d1.mesh.t].mean(0)
    assert element_sizes(d1.mesh.p, d1.mesh.t)[(c1 > 30.0) & (c1 < 45.0)].max() <= 0.25 * 1.05
    assert d1.ndof > 1.5 * dom.ndof
    # the mesh was made for the tip at 20: the tip at 40, still inside the body's zone, is due
    assert not ad.due(dom, body_and_tip(dom, 20.0), 1)
    assert ad.due(dom, body_and_tip(dom, 40.0), 1)
    saved = ad.save()
    again = Adapter(base, s)
    again.restore(saved)
    np.testing.assert_array_equal(again.core, ad.core)
    old = dict(saved, adapt_core=saved["adapt_core"][:2, saved["adapt_core"][2] == 0.25])  # a one-zone checkpoint
    again.restore(old)
    assert again.core.shape[0] == 3 and (again.core[2] == 0.25).all()


@pytest.mark.parametrize("criteria", [dict(grad_h=0.05, grad_A=0.02), dict(grad_h=0.1, grad_A=0.0, A_above=0.3)])
def test_the_compiled_due_check_marks_as_marked_does(rng, criteria):
    """``Adapter.due`` asks a compiled one-pass kernel whether any element outside the safe zone
    is marked: it must answer as ``marks`` does, on random states and element sets, and at
    the edges: a gradient equal to its threshold, A equal to the fluidized level."""
    import dataclasses

    from fem_avalanche.meshing.adapt import FLUIDIZED, _any_marked, element_gradients

    base = M.rectangle(40.0, 8.0, 2.0)
    ad = Adapter(base, AdaptSettings(**{**ADAPT, **criteria}))
    dom = ad.adapted(base, Initial(x_center=20.0, width=10.0)(base))
    p, t, ne, n = dom.mesh.p, dom.mesh.t, dom.mesh.t.shape[1], dom.ndof

    def agree(u, among, s):
        ad.s = s
        expected = bool(ad.marks(dom, u)[among].any())
        got = _any_marked(p, t, among, u[:n][dom.dof], u[n:][dom.dof], float(s.A_above), float(s.grad_h),
                          float(s.grad_A))
        assert got == expected
        return expected

    s0, answers = ad.s, set()
    for _ in range(40):
        u = np.concatenate([1.0 + rng.random(n), np.where(rng.random(n) < 0.5, 0.0, rng.random(n))])
        u[n:] *= rng.choice([1e-4, 0.01, 1.0])  # all static, barely moving, or fluid
        among = np.flatnonzero(rng.random(ne) < rng.choice([0.0, 0.002, 0.05, 1.0]))
        answers.add(agree(u, among, s0))
    assert answers == {True, False}
    u = np.concatenate([1.0 + rng.random(n), rng.random(n)])
    every = np.arange(ne)
    top = element_gradients(p, t, u[:n][dom.dof]).max()  # threshold = the largest gradient: none exceeds it
    assert not agree(u, every, dataclasses.replace(s0, grad_h=float(top), grad_A=0.0, A_above=0.0))
    u[n:] = np.where(u[n:] < 0.5, 0.0, FLUIDIZED)  # A at the fluidized level: nothing counts as moving
    assert not agree(u, every, dataclasses.replace(s0, grad_h=1e-9, A_above=0.0))


def test_dx_min_at_the_base_size_leaves_the_base_mesh():
    """dx_min = dx_max: every element is already at the finest size; the base comes back unchanged."""
    base = M.rectangle(40.0, 8.0, 2.0)
    ad = Adapter(base, AdaptSettings(**{**ADAPT, "dx_min": 2.0}))
    dom = ad.adapted(base, Initial(x_center=20.0, width=10.0)(base))
    assert np.array_equal(dom.mesh.p, base.mesh.p) and np.array_equal(dom.mesh.t, base.mesh.t)


def test_locate_agrees_with_matplotlibs_trifinder_on_nodes_inside_and_outside(rng):
    """Points on nodes of the mesh, inside elements and outside it: each lies in the element
    found (or is reported outside), with the barycentric weights that rebuild it, as matplotlib's
    TriFinder (another point-location method) says."""
    from matplotlib.tri import Triangulation

    base = M.rectangle(60.0, 12.0, 2.0)
    mesh = Adapter(base, AdaptSettings(**ADAPT)).adapted(base, Initial(x_center=20.0, width=10.0)(base)).mesh
    p, t = mesh.p, mesh.t
    pts = np.hstack([p[:, rng.choice(p.shape[1], 300, replace=False)],  # on nodes
                     np.array([rng.uniform(0, 60, 300), rng.uniform(0, 12, 300)]),
                     np.array([[-1.0, 61.0, 30.0], [5.0, 5.0, 12.5]])])  # outside
    elem, w = locate(mesh, pts)
    assert np.all(elem[-3:] == -1) and np.all(w[:, -3:] == 0)
    inside = elem >= 0
    assert inside[:-3].all()
    np.testing.assert_allclose((p[:, t[:, elem[inside]]] * w[None, :, inside]).sum(1), pts[:, inside], atol=1e-12)
    assert w[:, inside].min() >= -1e-12 and np.allclose(w[:, inside].sum(0), 1.0)
    ref = Triangulation(p[0], p[1], t.T).get_trifinder()(pts[0], pts[1])
    assert np.all((ref >= 0) == inside)
    # on a node or an edge several elements contain the point: then the node's weight is 1
    same = elem == ref
    assert same[300:-3].mean() > 0.95 and np.all(w[:, :300].max(0) > 1 - 1e-12)


def test_transfer_keeps_mass_positivity_and_the_flat_deposit(rng):
    base = M.rectangle(60.0, 12.0, 2.0)
    ad = Adapter(base, AdaptSettings(**ADAPT))
    ini = Initial(x_center=20.0, width=10.0, noise=0.2, seed=3)
    old = ad.adapted(base, ini(base))
    u = ini(old)
    flat = np.abs(old.dof_coords[0] - 48.0) < 8.0  # the noise-free deposit: h0 exactly, A = 0 (x periodic)
    u[: old.ndof][flat], u[old.ndof:][flat] = 2.285, 0.0
    new = ad.adapted(old, Initial(x_center=30.0, width=10.0)(old))  # a mesh made for another state
    S0, S1 = P1System(old, Parameters()), P1System(new, Parameters())
    v = transfer(old, new, u, S0.mass, S1.mass)
    assert abs(S1.total_mass(v) / S0.total_mass(u) - 1) < 1e-13
    assert v[new.ndof:].min() >= 0 and v[: new.ndof].min() > 0
    far = np.abs(new.dof_coords[0] - 48.0) < 5.0
    assert np.all(v[: new.ndof][far] == 2.285) and np.all(v[new.ndof:][far] == 0.0)  # bit for bit
    # onto a refinement of the old mesh the function is kept, and so is the mass without correction
    fine = M.refined(old)
    S2 = P1System(fine, Parameters())
    w = transfer(old, fine, u, S0.mass, S2.mass)
    pts = np.array([rng.uniform(0, 60, 500), rng.uniform(0, 12, 500)])
    on_old = sampling_matrix(old.mesh, pts) @ u[: old.ndof][old.dof]
    on_fine = sampling_matrix(fine.mesh, pts) @ w[: fine.ndof][fine.dof]
    np.testing.assert_allclose(on_fine, on_old, rtol=1e-13)
    assert abs(S2.total_mass(w) / S0.total_mass(u) - 1) < 1e-13


def adaptive_config(**extra):
    sections = dict(mesh=dict(Lx=60.0, Ly=12.0), initial=dict(x_center=15.0, width=10.0, noise=0.01, seed=2),
                    time=dict(t_end=3.0, rtol=1e-2, atol=1e-2), output=dict(interval=1.0), adapt=dict(ADAPT))
    for k, v in extra.items():
        sections.setdefault(k, {}).update(v)
    return small_config(**sections)


@pytest.mark.parametrize("linear,sides", [("direct", {}), ("amg", {}),
                                          ("direct", dict(bottom="wall", top="wall"))])
def test_adaptive_run_conserves_mass_and_writes_each_frame_on_its_mesh(tmp_path, linear, sides):
    cfg = adaptive_config(solver=dict(linear=linear), mesh=sides)
    out = str(tmp_path / "run")
    summary = Simulation(cfg).run(out)
    d = read_diagnostics(os.path.join(out, "diagnostics.csv"))
    assert len(np.unique(d["nodes"])) > 1  # the mesh changed during the run
    assert np.abs(d["mass_drift"]).max() < 1e-12 and abs(summary.mass_drift) < 1e-12
    assert d["A_min_raw"].min() > -1e-8 and d["h_min"].min() > 0
    frames = sorted(glob.glob(os.path.join(out, "fields_*.vtu")))
    sizes = {meshio.read(f).points.shape[0] for f in frames}
    assert len(frames) == 4 and len(sizes) > 1
    if linear == "direct" and not sides:  # the offline analysis reads each frame on its own mesh
        rows = render.analyze(out).rows
        assert len(rows) == 4 and rows[-1]["x0_mean"] > rows[0]["x0_mean"] + 2.0
        assert rows[-1]["x0_mean"] == pytest.approx(d["x0_mean"][-1], abs=1e-9)


def test_adaptive_run_on_an_open_domain_keeps_the_mass_balance_and_the_inflow(tmp_path):
    """Inflow on the left, outflow on the right: across every adaptation the mass changes only by
    the boundary fluxes (the held inflow dofs take no part in the transfer's correction), and
    the inflow keeps h_in and A = 0."""
    cfg = adaptive_config(mesh=dict(left="inflow", right="outflow", bottom="wall", top="wall"))
    sim = Simulation(cfg)
    sim.run(str(tmp_path / "run"))
    d = read_diagnostics(os.path.join(str(tmp_path / "run"), "diagnostics.csv"))
    assert len(np.unique(d["nodes"])) > 5 and d["flux_in"][-1] > 0
    assert np.abs(d["mass_balance"]).max() < 1e-12
    held = sim.system.dirichlet
    assert len(held) and np.all(sim.h[held] == sim.inflow_values[0]) and np.abs(sim.A[held]).max() < 1e-12


def test_adaptive_restart_repeats_the_run(tmp_path):
    cfg = adaptive_config()
    whole = Simulation(cfg)
    whole.run(str(tmp_path / "whole"))
    part = str(tmp_path / "part")
    Simulation(cfg.updated(time=dict(t_end=2.0))).run(part)  # an output time of the whole run
    again = Simulation(cfg)
    again.run(part, restart=True)
    assert again.domain.mesh.p.shape == whole.domain.mesh.p.shape
    np.testing.assert_allclose(again.state.u, whole.state.u, rtol=0, atol=1e-12)
    a = read_diagnostics(os.path.join(part, "diagnostics.csv"))
    b = read_diagnostics(os.path.join(str(tmp_path / "whole"), "diagnostics.csv"))
    np.testing.assert_array_equal(a["nodes"], b["nodes"])


def test_coarsening_never_changes_the_fields_by_more_than_transfer_tol(tmp_path):
    """A rough deposit (noise 0.2) that the front leaves behind is coarsened: without the check a
    transfer changes h by several times the step's tolerance; with it (the default, 1) by at most
    that, the old sizes kept where needed. A restart carries the kept sizes and repeats the run."""
    def errors(out):
        with open(os.path.join(out, "adaptations.csv")) as f:
            return np.array([float(r["transfer_error"]) for r in csv.DictReader(f)])

    rough = adaptive_config(initial=dict(noise=0.2))
    off = str(tmp_path / "off")
    summary = Simulation(rough.updated(adapt=dict(transfer_tol=0.0))).run(off)
    assert errors(off).max() > 2.0 and summary.transfer_error_max == errors(off).max()
    on = str(tmp_path / "on")
    whole = Simulation(rough)
    summary = whole.run(on)
    assert errors(on).max() <= 1.0 and whole.adapter.keep.shape[1] > 0
    assert summary.adaptations == len(errors(on)) and summary.transfer_error_max == errors(on).max()
    part = str(tmp_path / "part")
    first = Simulation(rough.updated(time=dict(t_end=2.0)))
    first.run(part)
    assert first.adapter.keep.shape[1] > 0  # the checkpoint at t = 2 has kept sizes to carry
    again = Simulation(rough)
    again.run(part, restart=True)
    np.testing.assert_array_equal(again.adapter.keep, whole.adapter.keep)
    np.testing.assert_allclose(again.state.u, whole.state.u, rtol=0, atol=1e-12)


def test_adaptive_run_matches_the_uniform_fine_run(tmp_path):
    """The front on the adaptive mesh (dx 0.5 at the front, 2 elsewhere) against uniform dx = 0.5."""
    cfg = adaptive_config(time=dict(t_end=6.0), initial=dict(noise=0.0), output=dict(interval=6.0),
                          mesh=dict(Lx=90.0))
    ad = Simulation(cfg)
    ad.run(str(tmp_path / "ad"))
    uni = Simulation(cfg.updated(adapt=dict(enabled=False), mesh=dict(dx=0.5)))
    uni.run(str(tmp_path / "uni"))
    da = read_diagnostics(str(tmp_path / "ad" / "diagnostics.csv"))
    du = read_diagnostics(str(tmp_path / "uni" / "diagnostics.csv"))
    assert da["nodes"].max() < 0.5 * du["nodes"][0]
    assert abs(da["x0_mean"][-1] - du["x0_mean"][-1]) < 0.02 * (du["x0_mean"][-1] - du["x0_mean"][0])
    assert da["h_max"][-1] == pytest.approx(du["h_max"][-1], rel=2e-3)


def _planar_speed(out, sets, window=(30.0, 60.0)):
    """The Fig. 3 avalanche on a periodic strip 2 wide and without noise (a planar front, as in
    benchmarks/planar_front.py): the slope of its mean A-centroid over ``window``."""
    from fem_avalanche.config import loader as config
    from fem_avalanche.runner.analysis import fit_slope

    from conftest import EXAMPLES

    base = ["mesh.Ly=2.0", "adapt.dx_max=2.0", "initial.noise=0.0", f"time.t_end={window[1]}",
            f"output.interval={window[1]}",  # one fine zone, as the measurements quoted were made
            "adapt.body_dx=0", "adapt.grad_h=0.05", "adapt.grad_A=0.02", "time.rtol=0.01", "time.atol=0.01"]
    Simulation(config.load(os.path.join(EXAMPLES, "fig3_adaptive.toml"), base + sets)).run(out)
    d = read_diagnostics(os.path.join(out, "diagnostics.csv"))
    assert np.abs(d["mass_drift"]).max() < 1e-12
    return fit_slope(d["t"], d["centroid_x_mean"], t_from=window[0], t_to=window[1])


@pytest.mark.slow
def test_planar_front_speed_converges_and_the_adaptive_mesh_adds_no_error(tmp_path):
    """The front speed at dx_min = 1, 0.5, 0.25 rises monotonically with an observed order
    between 1 and 2 (docs/adaptive.md: 1.2-1.4), and the adaptive dx_min = 0.5 run moves as the
    uniform dx = 0.5 one, within a twentieth of the change from 0.5 to 0.25 (measured: 1e-3)."""
    V = [_planar_speed(str(tmp_path / f"ad{d}"), [f"adapt.dx_min={d}"]) for d in (1.0, 0.5, 0.25)]
    assert V[0] < V[1] < V[2]
    order = np.log2((V[1] - V[0]) / (V[2] - V[1]))
    assert 1.0 < order < 2.0, (V, order)
    uniform = _planar_speed(str(tmp_path / "uni"), ["adapt.enabled=false", "mesh.dx=0.5"])
    assert abs(uniform - V[1]) < 0.05 * (V[2] - V[1]), (V, uniform)


def test_run_reports_the_transfer_error_and_warns_when_the_check_could_not_meet_it(tmp_path, capsys, monkeypatch):
    """`fem-avalanche run` prints the adaptations and the largest transfer error; if remaking the mesh
    could not bring it under adapt.transfer_tol (here: no remakes allowed), a warning line. A forced
    rerun without [adapt] does not leave the old adaptations.csv behind."""
    from fem_avalanche.cli import main
    from fem_avalanche.runner import adaptive

    path = tmp_path / "rough.toml"
    path.write_text(adaptive_config(initial=dict(noise=0.2)).to_toml())
    out = str(tmp_path / "run")
    assert main(["run", str(path), "--out", out]) == 0
    said = capsys.readouterr().out
    assert "adaptations (adaptations.csv); largest transfer error" in said and "warning" not in said
    monkeypatch.setattr(adaptive, "KEEP_PASSES", 0)
    assert main(["run", str(path), "--out", out, "--force"]) == 0
    assert "warning: a new mesh changed the fields by" in capsys.readouterr().err
    assert main(["run", str(path), "--out", out, "--force", "--set", "adapt.enabled=false"]) == 0
    assert not os.path.exists(os.path.join(out, "adaptations.csv"))


def test_a_marking_uniform_across_gives_a_mesh_that_repeats_across_the_seam_too():
    """A stripe (uniform in y) on a periodic base: every adapted mesh repeats with the base cell
    in y, the rows at the seam y = 0 = Ly included (the closure of the refinement passes across
    the seam as across any interior line; refining the partner of a split seam facet whole
    instead gave the rows at the seam 2 nodes more)."""
    b = 2.0
    base = M.rectangle(60.0, 16.0, b)
    ad = Adapter(base, AdaptSettings(**{**ADAPT, "dx_min": 0.25, "buffer": 2.0}))
    c = b / 16
    dom = base
    for x_center in (20.0, 23.0, 27.0):
        dom = ad.adapted(dom, Initial(x_center=x_center, width=10.0)(dom))
        cells = {(round(x / c), round(y / c) % round(16.0 / c)) for x, y in dom.mesh.p.T}
        shifted = {(i, (j + 16) % round(16.0 / c)) for i, j in cells}
        assert cells == shifted, len(cells ^ shifted)
        check_mesh(dom, base)


def test_a_restart_refuses_a_run_whose_front_or_adaptations_went_missing(tmp_path):
    """front.npz and adaptations.csv carry history the checkpoint does not: a restart without
    either is refused (exit 2's InputError), and goes on once it is back."""
    cfg = adaptive_config()
    part = str(tmp_path / "part")
    Simulation(cfg.updated(time=dict(t_end=2.0))).run(part)
    with open(os.path.join(part, "adaptations.csv")) as f:
        lines = f.readlines()
    assert len(lines) > 2  # the run adapted
    for name in ("front.npz", "adaptations.csv"):
        path = os.path.join(part, name)
        kept = open(path, "rb").read()
        os.unlink(path)
        with pytest.raises(InputError, match=name):
            Simulation(cfg).run(part, restart=True)
        with open(path, "wb") as f:
            f.write(kept)
    Simulation(cfg).run(part, restart=True)  # intact again: it continues


@pytest.mark.parametrize("signal_name,when", [("SIGTERM", "mid"), ("SIGINT", "mid"), ("SIGTERM", "due")])
def test_an_adaptive_amg_run_stopped_between_outputs_restarts_bit_for_bit(tmp_path, signal_name, when, monkeypatch):
    """A stop between output times saves the AMG preconditioners' matrices with the state, so
    the restart rebuilds the same ones and repeats the run that was not stopped exactly: the
    same meshes, steps and fields (before, it drifted by the Krylov tolerance and a later mesh
    could differ by a few elements). "due": the stop lands on a step after which the mesh was
    due; the continued run adapts before its first step, as the whole run did (before, it took
    that step on the old mesh)."""
    from fem_avalanche.errors import request_stop
    from fem_avalanche.runner.adaptive import AdaptiveMesh
    from fem_avalanche.solver.timestep import BDF2

    cfg = adaptive_config(solver=dict(linear="amg", amg_reuse_steps=8), output=dict(interval=3.0))
    whole = Simulation(cfg)
    whole.run(str(tmp_path / "whole"))
    part = str(tmp_path / "part")
    step, due, calls = BDF2.step, AdaptiveMesh.due, []

    def stepping(self, state, dt):  # every mesh's stepper, not only the first's
        calls.append(1)
        if len(calls) == 23:  # between two rebuilds of the kept hierarchies, after adaptations
            request_stop(signal_name)
        return step(self, state, dt)

    def due_then_stop(self, disc, u):
        calls.append(1)
        if due(self, disc, u) and len(calls) > 20:
            request_stop(signal_name)
        return self.pending
    if when == "mid":
        monkeypatch.setattr(BDF2, "step", stepping)
    else:
        monkeypatch.setattr(AdaptiveMesh, "due", due_then_stop)
    with pytest.raises(RunError, match="interrupted"):
        Simulation(cfg).run(part)
    monkeypatch.setattr(BDF2, "step", step)
    monkeypatch.setattr(AdaptiveMesh, "due", due)
    ck = checkpoint.read(part)
    assert "pc_A_data" in ck and 0 < int(ck["pc_age"])  # a kept hierarchy was saved, mid-life
    assert bool(ck["adapt_pending"]) == (when == "due")
    again = Simulation(cfg)
    again.run(part, restart=True)
    a = read_diagnostics(os.path.join(part, "diagnostics.csv"))
    b = read_diagnostics(os.path.join(str(tmp_path / "whole"), "diagnostics.csv"))
    np.testing.assert_array_equal(a["nodes"], b["nodes"])
    np.testing.assert_array_equal(a["krylov_iterations"], b["krylov_iterations"])
    np.testing.assert_array_equal(again.state.u, whole.state.u)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_an_adaptive_run_signalled_on_the_command_line_restarts_to_the_same_bits(tmp_path, sig):
    """The batch system's stop, Ctrl-C and a kill, wherever they land in an adaptive AMG run: the
    restart (after a kill from the last output's checkpoint, else from the stop's) ends with the
    uninterrupted run's meshes, steps and fields, bit for bit."""
    cfg = adaptive_config(solver=dict(linear="amg", amg_reuse_steps=8), time=dict(t_end=10.0),
                          output=dict(interval=2.5))
    path = tmp_path / "config.toml"
    path.write_text(cfg.to_toml())
    whole = str(tmp_path / "whole")
    Simulation(cfg).run(whole)
    out = str(tmp_path / "cut")
    argv = [sys.executable, "-m", "fem_avalanche.cli", "run", str(path), "--out", out]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    diag, deadline = os.path.join(out, "diagnostics.csv"), time.time() + 120
    while time.time() < deadline and not (os.path.exists(diag) and sum(1 for _ in open(diag)) > 55):
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 1), err
    stopped = float(checkpoint.read(out)["times"][-1])
    assert 0 < stopped < 10.0, err  # stopped before the end (112 steps; outputs at steps 46, 72, 93)
    again = subprocess.run(argv + ["--restart"], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    a, b = read_diagnostics(diag), read_diagnostics(os.path.join(whole, "diagnostics.csv"))
    for key in ("t", "nodes", "newton_iterations", "krylov_iterations", "h_max"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"{key}, stopped at t = {stopped}")
    np.testing.assert_array_equal(checkpoint.read(out)["states"], checkpoint.read(whole)["states"])


def test_each_adaptation_frees_the_old_meshs_linear_solver(tmp_path, monkeypatch):
    """A solver with PETSc objects (``close``) is freed when its mesh is replaced, not left to the
    collector: without it a 2-rank Fig. 3 run held every old mesh's hypre hierarchies (12 GB at
    t = 380, killed for memory; 775 against 430 MB after 22 adaptations of a third of the domain)."""
    from fem_avalanche.solver.linalg import LinearSolver

    closed = []
    monkeypatch.setattr(LinearSolver, "close", lambda self: closed.append(self))
    summary = Simulation(adaptive_config()).run(str(tmp_path / "run"))
    assert summary.adaptations > 2 and len(closed) == summary.adaptations
    assert len({id(s) for s in closed}) == len(closed)  # each mesh's own solver, once


def test_dx_min_is_the_size_the_mesh_has_everywhere():
    """On a base whose cells are not dx_max (57 x 12 in cells of 1.9), dx_min = 0.5 becomes
    1.9 / 4 = 0.475: the front's cells have that size, the size field reaches it at the front, and
    the scheme's coarse-mesh warning and the run's front size read it."""
    cfg = adaptive_config(mesh=dict(Lx=57.0, Ly=11.4))
    sim = Simulation(cfg)
    a = sim.adapter
    assert abs(a.base_size - 1.9) < 1e-12 and a.levels == 2
    assert sim.front_dx == a.dx_fine == pytest.approx(0.475, rel=1e-12)
    sizes = element_sizes(sim.domain.mesh.p, sim.domain.mesh.t)
    assert sizes.min() == pytest.approx(a.dx_fine, rel=1e-9)
    core = a.core[:, :5]
    np.testing.assert_allclose(a.target(core[:2], a.zones_of(core)), a.dx_fine, rtol=1e-12)
