"""Meshes: periodic DOF maps, boundary tags, and clear refusals of bad meshes."""
import os

import meshio
import numpy as np
import pytest

from fem_avalanche.meshing import domain as mesh

from conftest import MESHES


def test_structured_periodic_dof_count():
    d = mesh.rectangle(10, 4, 0.5)
    assert d.ndof == 20 * 8  # each periodic image (and the 4 corners) folded onto one dof
    assert d.mesh.p.shape[1] == 21 * 9  # unfolded geometry keeps every node
    assert d.quality()["obtuse"] == 0


def test_periodic_images_have_matching_coordinates():
    for d in (mesh.rectangle(10, 4, 0.5), mesh.gmsh_rectangle(10, 4, 0.7)):
        p = d.mesh.p
        for k in range(d.ndof):
            nodes = np.flatnonzero(d.dof == k)
            # images differ by whole periods only
            dx = np.mod(p[0, nodes] - p[0, nodes[0]] + 1e-9, 10.0) - 1e-9
            dy = np.mod(p[1, nodes] - p[1, nodes[0]] + 1e-9, 4.0) - 1e-9
            assert np.abs(dx).max() < 1e-9 and np.abs(dy).max() < 1e-9


def test_gmsh_periodic_rectangle_matches_node_counts():
    d = mesh.gmsh_rectangle(20, 8, 1.0)
    x = d.mesh.p[0]
    left, right = np.isclose(x, 0).sum(), np.isclose(x, 20).sum()
    assert left == right
    corners = d.dof[[np.argmin(np.hypot(*(d.mesh.p - np.array([[cx], [cy]]))))
                     for cx, cy in ((0, 0), (20, 0), (0, 8), (20, 8))]]
    assert len(set(corners)) == 1


def test_shipped_meshes_have_the_documented_tags():
    chute = mesh.load(os.path.join(MESHES, "chute_small.msh"))
    assert {k for k, v in chute.boundaries.items() if len(v)} == {"wall", "inflow", "outflow"}
    np.testing.assert_allclose(chute.mesh.p[0, chute.boundary_nodes("inflow")], 0.0)
    np.testing.assert_allclose(chute.mesh.p[0, chute.boundary_nodes("outflow")], 40.0)
    strip = mesh.load(os.path.join(MESHES, "strip_walled.msh"), periodic="x")
    assert strip.periodic == "x" and len(strip.boundaries["wall"]) > 0
    assert len(strip.boundaries["inflow"]) == 0
    wall_y = strip.mesh.p[1, strip.boundary_nodes("wall")]
    assert np.all(np.isclose(wall_y, 0) | np.isclose(wall_y, 10))


def _write(tmp_path, points, cells, name="m.msh", **kw):
    path = str(tmp_path / name)
    meshio.write(path, meshio.Mesh(points, cells, **kw), file_format="gmsh22", binary=False)
    return path


def _square(nx=4):
    """A counter-clockwise triangulation of the unit square (skfem sorts element nodes)."""
    d = mesh.rectangle(1.0, 1.0, 1.0 / nx)
    p, t = d.mesh.p, d.mesh.t.T.copy()
    a, b, c = p[:, t[:, 0]], p[:, t[:, 1]], p[:, t[:, 2]]
    cw = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) < 0
    t[cw] = t[cw][:, ::-1]
    return np.vstack([p, np.zeros(p.shape[1])]).T, t, d


def test_refuses_untagged_boundary(tmp_path):
    p, t, _ = _square()
    path = _write(tmp_path, p, [("triangle", t)])
    with pytest.raises(mesh.MeshError, match="without a tag"):
        mesh.load(path)
    # periodic in both directions, nothing needs a tag
    assert mesh.load(path, periodic="xy").ndof == 16


def test_refuses_non_matching_periodic_sides(tmp_path):
    p, t, _ = _square()
    right = np.flatnonzero(np.isclose(p[:, 0], 1.0) & (p[:, 1] > 0.1) & (p[:, 1] < 0.9))
    p[right[0], 1] += 0.05
    path = _write(tmp_path, p, [("triangle", t)])
    with pytest.raises(mesh.MeshError, match="periodic sides in x do not match"):
        mesh.load(path, periodic="xy")


def test_refuses_inverted_and_degenerate_elements(tmp_path):
    p, t, _ = _square()
    bad = t.copy()
    bad[3] = bad[3, ::-1]
    with pytest.raises(mesh.MeshError, match="inverted"):
        mesh.load(_write(tmp_path, p, [("triangle", bad)], "inv.msh"), periodic="xy")
    deg = np.vstack([t, [[0, 1, 2]]])
    p2 = p.copy()
    p2[2] = 0.5 * (p2[0] + p2[1])  # collinear
    with pytest.raises(mesh.MeshError, match="degenerate"):
        mesh.load(_write(tmp_path, p2, [("triangle", deg)], "deg.msh"))


def test_refuses_wrong_element_type_and_unknown_tags(tmp_path):
    quads = np.array([[0, 1, 2, 3]])
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    with pytest.raises(mesh.MeshError, match="no linear triangles"):
        mesh.load(_write(tmp_path, pts, [("quad", quads)], "q.msh"))
    p, t, d = _square()
    bf = d.mesh.facets[:, d.mesh.boundary_facets()].T
    path = _write(tmp_path, p, [("triangle", t), ("line", bf)], "tags.msh",
                  cell_data={"gmsh:physical": [np.full(len(t), 9), np.full(len(bf), 7)],
                             "gmsh:geometrical": [np.full(len(t), 1), np.full(len(bf), 1)]},
                  field_data={"slipway": np.array([7, 1]), "domain": np.array([9, 2])})
    with pytest.raises(mesh.MeshError, match="unknown boundary tag 'slipway'"):
        mesh.load(path)
    with pytest.raises(mesh.MeshError, match="not found"):
        mesh.load(str(tmp_path / "missing.msh"))


def test_sides_must_pair_periodic():
    with pytest.raises(mesh.MeshError, match="both be periodic"):
        mesh.rectangle(4, 4, 1.0, left="wall")


def test_checkerboard_rectangle_is_non_obtuse_and_symmetric_in_y():
    """Alternating diagonals: right triangles only, and y -> Ly - y maps the mesh onto itself
    (parallel diagonals do not), so elongated cells do not drift transverse modes in y."""
    for diagonals, symmetric in (("checker", True), ("parallel", False)):
        dom = mesh.rectangle(8.0, 6.0, 1.0, 1.5, diagonals=diagonals)
        q = dom.quality()
        assert q["obtuse"] == 0 and q["max_angle"] == pytest.approx(90.0)
        p, t = dom.mesh.p, dom.mesh.t

        def triangles(x, y):
            return {frozenset((round(x[v], 9), round(y[v], 9)) for v in tri) for tri in t.T}
        assert (triangles(p[0], p[1]) == triangles(p[0], 6.0 - p[1])) is symmetric
    with pytest.raises(mesh.MeshError, match="diagonals"):
        mesh.rectangle(8.0, 6.0, 1.0, diagonals="zigzag")


def test_refined_domain_keeps_periodicity_and_tags():
    """Uniform refinement of a tagged structured rectangle is the rectangle at half the size;
    a refined gmsh mesh stays periodic (the images match) and keeps its area."""
    coarse = mesh.rectangle(8.0, 4.0, 1.0, left="inflow", right="outflow")
    fine, direct = mesh.refined(coarse), mesh.rectangle(8.0, 4.0, 0.5, left="inflow", right="outflow")
    assert fine.ndof == direct.ndof and fine.periodic == "y"
    for tag in ("inflow", "outflow", "wall"):
        assert len(fine.boundaries[tag]) == len(direct.boundaries[tag]) == 2 * len(coarse.boundaries[tag])
        assert np.allclose(np.sort(fine.mesh.p[0, fine.boundary_nodes(tag)]),
                           np.sort(direct.mesh.p[0, direct.boundary_nodes(tag)]))
    g = mesh.refined(mesh.gmsh_rectangle(6.0, 3.0, 1.0), 2)
    assert g.periodic == "xy"
    x, y = g.mesh.p
    for axis, L in ((x, 6.0), (y, 3.0)):
        lo, hi = np.flatnonzero(np.isclose(axis, 0)), np.flatnonzero(np.isclose(axis, L))
        assert len(lo) == len(hi) and set(g.dof[lo]) == set(g.dof[hi])
    from fem_avalanche.solver.assembly import P1System
    from fem_avalanche.solver.model import Parameters
    assert np.isclose(P1System(g, Parameters()).mass.sum(), 18.0)


def test_meshtri_facets_are_scikit_fems(rng):
    """The integer-key facets (meshtri.py) are skfem's own, numbering included, on a structured
    mesh, a gmsh mesh and random red-green-blue refinements of both."""
    import skfem

    from fem_avalanche.meshing.meshtri import MeshTri

    for d in (mesh.rectangle(10, 4, 0.5), mesh.gmsh_rectangle(10, 4, 0.7)):
        m = MeshTri(d.mesh.p, d.mesh.t)
        for _ in range(3):
            m = m.refined(np.flatnonzero(rng.random(m.t.shape[1]) < 0.2))
            assert type(m) is MeshTri
            ref = skfem.MeshTri(m.p, m.t)
            np.testing.assert_array_equal(m.facets, ref.facets)
            np.testing.assert_array_equal(m.t2f, ref.t2f)
            np.testing.assert_array_equal(m.boundary_facets(), ref.boundary_facets())
