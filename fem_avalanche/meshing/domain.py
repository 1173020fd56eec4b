"""Meshes: structured and gmsh rectangles, chute meshes from files, and the periodic DOF map.

A periodic domain is a plain scikit-fem ``MeshTri`` on the *unfolded* geometry (periodic images
are separate nodes, so facets, boundary tags and VTK output keep working) plus a DOF map
``dof[node]`` that identifies the images. Assembly runs directly in DOF space; the restriction
matrix ``P`` (P[node, dof[node]] = 1) gives the same thing as ``P^T K P``.

Boundary tags: ``wall`` (no mass flux: the natural condition), ``inflow`` (h = h_in, A = 0 held),
``outflow`` (material leaves with the advective flux, zero diffusive flux). Every boundary facet
that is not periodic must carry one of them.
"""
from __future__ import annotations

import contextlib
import io
import os
import resource
import signal
import tempfile
import threading
from dataclasses import dataclass, field
from functools import cached_property

import meshio
import numpy as np
import scipy.sparse as sp

from ..extras import require
from ..progress import warn
from .geometry import jacobian
from .meshtri import MeshTri
from .periodic import MeshArgumentError, MeshError, edge_keys, on_low_side, periodic_dof_map

BOUNDARY_TAGS = ("wall", "inflow", "outflow")
SIDES = ("left", "right", "bottom", "top")
BYTES_PER_NODE = 3000  # a run's peak memory per node, measured (docs/performance.md: 2.2 GB at 800k, 7.9 at 3.2M)
MAX_NODES = 50_000_000  # the largest mesh made (150 GB at BYTES_PER_NODE): the same bound on every machine


def memory_limit() -> float | None:
    """The bytes this process may hold: the machine's memory, or less where a limit is set on the
    process (RLIMIT_AS, RLIMIT_DATA: a batch system's); None if unknown."""
    limits = []
    try:
        limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    for which in ("RLIMIT_AS", "RLIMIT_DATA"):
        soft = resource.getrlimit(getattr(resource, which))[0] if hasattr(resource, which) else -1
        if soft not in (-1, resource.RLIM_INFINITY):
            limits.append(soft)
    return float(min(limits)) if limits else None


def check_size(nodes: float, key: str) -> None:
    """Refuse, before allocating, a mesh of more than MAX_NODES nodes, or one whose run would need
    more memory than this process may hold (``memory_limit``, at BYTES_PER_NODE); ``key``: the
    argument or config key that sets its size. Warn above 80% of that memory."""
    need = nodes * BYTES_PER_NODE
    named = key.isidentifier()  # an argument (rendered by the caller), or already a config key
    what = ("{" + key + "}" if named else key) + " gives about {n:.3g} nodes (about {gb:.3g} GB);"
    if not nodes <= MAX_NODES:
        raise MeshArgumentError(what + " at most {k:.3g}", *((key,) if named else ()), n=nodes, gb=need / 2**30,
                                k=MAX_NODES)
    limit = memory_limit()
    if limit is None:
        return
    if need > limit:
        raise MeshArgumentError(what + " this process may use {have:.3g} GB", *((key,) if named else ()), n=nodes,
                                gb=need / 2**30, have=limit / 2**30)
    if need > 0.8 * limit:
        warn("mesh", f"about {nodes:.3g} nodes need about {need / 2**30:.3g} GB; this process may use"
                     f" {limit / 2**30:.3g} GB")


@dataclass
class Domain:
    """A triangulated chute: unfolded mesh, periodic DOF map and tagged boundary facets.

    Attributes
    ----------
    mesh : skfem.MeshTri
        The unfolded mesh: periodic images are separate nodes.
    dof : ndarray of int
        node -> dof: the periodic images of a node share its dof.
    periodic : str
        The periodic directions, a subset of "xy".
    boundaries : dict of str to ndarray
        tag (``wall``, ``inflow``, ``outflow``, ...) -> its facets.
    source : str
        Where the mesh came from (for messages and logs).
    """

    mesh: MeshTri
    dof: np.ndarray  # node -> dof
    periodic: str = ""  # subset of "xy"
    boundaries: dict = field(default_factory=dict)  # tag -> facet indices
    source: str = ""

    @property
    def ndof(self) -> int:
        return int(self.dof.max()) + 1

    @property
    def nodes(self) -> int:
        """The whole mesh's nodes (periodic images counted apart)."""
        return self.mesh.p.shape[1]

    @property
    def cells(self) -> int:
        """The whole mesh's triangles."""
        return self.mesh.t.shape[1]

    @cached_property
    def P(self) -> sp.csr_matrix:
        """Restriction matrix, nodes x dofs."""
        n = self.mesh.p.shape[1]
        return sp.csr_matrix((np.ones(n), (np.arange(n), self.dof)), shape=(n, self.ndof))

    @cached_property
    def bbox(self):
        p = self.mesh.p
        return p[0].min(), p[0].max(), p[1].min(), p[1].max()

    @cached_property
    def dof_coords(self) -> np.ndarray:
        """Coordinates of each dof: of its node, or of its periodic image on the low side of each
        seam (x = x0, y = y0), whatever the numbering."""
        rep = np.full(self.ndof, -1)
        rep[self.dof[::-1]] = np.arange(len(self.dof))[::-1]
        return on_low_side(self.mesh.p[:, rep], self.bbox, self.periodic) if self.periodic else self.mesh.p[:, rep]

    def boundary_nodes(self, tag: str) -> np.ndarray:
        facets = self.boundaries.get(tag)
        if facets is None or not len(facets):  # without building the mesh's facets
            return np.zeros(0, dtype=int)
        return np.unique(self.mesh.facets[:, facets])

    def boundary_dofs(self, tag: str) -> np.ndarray:
        return np.unique(self.dof[self.boundary_nodes(tag)])

    def quality(self) -> dict:
        """Element count, smallest and largest angle (degrees), number of obtuse triangles."""
        p, t = self.mesh.p, self.mesh.t
        angles = []
        for k in range(3):
            a, b, c = p[:, t[k]], p[:, t[(k + 1) % 3]], p[:, t[(k + 2) % 3]]
            u, v = b - a, c - a
            cos = (u * v).sum(0) / np.sqrt((u * u).sum(0) * (v * v).sum(0))
            angles.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
        ang = np.array(angles)
        return dict(nodes=p.shape[1], dofs=self.ndof, elements=t.shape[1],
                    min_angle=float(ang.min()), max_angle=float(ang.max()),
                    obtuse=int((ang.max(0) > 90.0 + 1e-9).sum()))

    def describe(self) -> str:
        q = self.quality()
        tags = ", ".join(f"{k}: {len(v)} facets" for k, v in self.boundaries.items() if len(v))
        # nodes as the files and the progress line count them; the periodic images share a dof
        shared = f"{q['dofs']} dofs, periodic images sharing one; " if q["dofs"] != q["nodes"] else ""
        return (f"{self.source}: {q['elements']} triangles, {q['nodes']} nodes"
                f" ({shared}periodic: {self.periodic or 'none'}; {tags or 'no tagged boundary'});"
                f" angles {q['min_angle']:.1f}-{q['max_angle']:.1f} deg, {q['obtuse']} obtuse")


def read_quietly(path: str):
    """meshio.read, its own messages (printed before it exits on a file it cannot read) held back:
    the caller says what went wrong, in one line."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return meshio.read(path)


# --- building domains -------------------------------------------------------------------------

def rectangle(Lx: float, Ly: float, dx: float, dy: float | None = None, diagonals: str = "parallel",
              **sides) -> Domain:
    """Structured rectangle [0, Lx] x [0, Ly] of right triangles (non-obtuse for any dx, dy).

    ``diagonals``: "parallel" (every cell cut the same way) or "checker" (alternating like a
    checkerboard: the mesh is then symmetric under y -> -y for an even number of rows, which
    matters on very elongated cells, where parallel diagonals make transverse modes drift in y).
    ``sides``: left/right/bottom/top = "periodic" (default) | "wall" | "inflow" | "outflow".

    Parameters
    ----------
    Lx, Ly : float
        The sides.
    dx : float
        The cells' size along x.
    dy : float, optional
        Along y (default dx).
    diagonals : str
        "parallel" or "checker".
    **sides : str
        The kind of each side (default "periodic").

    Returns
    -------
    Domain
    """
    dy_key = "dx" if dy is None else "dy"
    dy = dx if dy is None else dy
    for name, val in (("Lx", Lx), ("Ly", Ly), ("dx", dx), (dy_key, dy)):
        if not val > 0:
            raise MeshArgumentError("{" + name + "} must be > 0, got {v}", name, v=val)
    if diagonals not in ("parallel", "checker"):
        raise MeshArgumentError("{diagonals} must be 'parallel' or 'checker', got {v!r}", "diagonals", v=diagonals)
    check_size((Lx / dx + 1) * (Ly / dy + 1), "dx" if dx <= dy else dy_key)
    for name, L, h in (("dx", Lx, dx), (dy_key, Ly, dy)):
        if h > L:
            raise MeshArgumentError("{" + name + "} = {h:g} is larger than the domain ({L:g})", name, h=h, L=L)
    nx, ny = max(1, round(Lx / dx)), max(1, round(Ly / dy))
    mesh = MeshTri.init_tensor(np.linspace(0, Lx, nx + 1), np.linspace(0, Ly, ny + 1))
    if diagonals == "checker":
        gx, gy = np.meshgrid(np.linspace(0, Lx, nx + 1), np.linspace(0, Ly, ny + 1), indexing="ij")
        node = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
        i, j = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"))
        a, b, c, d = node[i, j], node[i + 1, j], node[i + 1, j + 1], node[i, j + 1]
        up = (i + j) % 2 == 0  # cut along a-c, else along b-d
        t = np.concatenate([np.where(up, [a, b, c], [a, b, d]), np.where(up, [a, c, d], [b, c, d])], axis=1)
        mesh = MeshTri(np.array([gx.ravel(), gy.ravel()]), t)
    kind = "structured" if diagonals == "parallel" else "structured checkerboard"
    return _domain_from_sides(mesh, _sides(sides), f"{kind} {nx}x{ny} rectangle {Lx:g}x{Ly:g}")


def gmsh_rectangle(Lx: float, Ly: float, size: float, path: str | None = None, **sides) -> Domain:
    """Unstructured (Frontal-Delaunay) rectangle from gmsh, periodic sides made with setPeriodic.

    The mesh is written as a .msh file (``path``, or a temporary file) and read back through
    meshio, so generated and user-supplied meshes take the same road.
    """
    for name, val in (("Lx", Lx), ("Ly", Ly), ("size", size)):
        if not val > 0:
            raise MeshArgumentError("{" + name + "} must be > 0, got {v}", name, v=val)
    check_size(1.2 * Lx * Ly / (0.87 * size**2), "size")  # about 1.15 nodes per size^2 from gmsh
    if size > min(Lx, Ly):
        raise MeshArgumentError("{size} = {v:g} is larger than the domain ({Lx:g} x {Ly:g})", "size", v=size, Lx=Lx,
                                Ly=Ly)
    sides = _sides(sides)
    with gmsh_session() as gmsh:
        gmsh.model.add("rectangle")
        g = gmsh.model.geo
        pts = [g.addPoint(x, y, 0) for x, y in ((0, 0), (Lx, 0), (Lx, Ly), (0, Ly))]
        # Opposite sides share an orientation so that setPeriodic's translation maps them.
        bottom, right = g.addLine(pts[0], pts[1]), g.addLine(pts[1], pts[2])
        top, left = g.addLine(pts[3], pts[2]), g.addLine(pts[0], pts[3])
        surf = g.addPlaneSurface([g.addCurveLoop([bottom, right, -top, -left])])
        g.synchronize()
        if sides["left"] == "periodic":
            gmsh.model.mesh.setPeriodic(1, [right], [left], [1, 0, 0, Lx, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])
        if sides["bottom"] == "periodic":
            gmsh.model.mesh.setPeriodic(1, [top], [bottom], [1, 0, 0, 0, 0, 1, 0, Ly, 0, 0, 1, 0, 0, 0, 0, 1])
        for tag in BOUNDARY_TAGS:
            curves = [c for c, s in zip((left, right, bottom, top), SIDES) if sides[s] == tag]
            if curves:
                gmsh.model.setPhysicalName(1, gmsh.model.addPhysicalGroup(1, curves), tag)
        gmsh.model.setPhysicalName(2, gmsh.model.addPhysicalGroup(2, [surf]), "domain")
        gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.option.setNumber("Mesh.Algorithm", 6)
        gmsh.model.mesh.generate(2)
        with tempfile.TemporaryDirectory() as tmp:
            target = path or os.path.join(tmp, "rectangle.msh")
            gmsh.write(target)
            periodic = ("x" if sides["left"] == "periodic" else "") + ("y" if sides["bottom"] == "periodic" else "")
            dom = load(target, periodic=periodic)
    dom.source = f"gmsh rectangle {Lx:g}x{Ly:g}, size {size:g}"
    return dom


@contextlib.contextmanager
def gmsh_session():
    """gmsh, initialized for one mesh. Ctrl-C interrupts it (gmsh's own handler ends the process
    before anything is written); Python's handler is restored afterwards, so a run that follows
    still saves its state on Ctrl-C."""
    gmsh = require("gmsh")

    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGINT) if main else None
    gmsh.initialize(interruptible=main)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        yield gmsh
    finally:
        gmsh.finalize()
        if main:
            signal.signal(signal.SIGINT, previous)


def refined(domain: Domain, times: int = 1) -> Domain:
    """Uniform refinement (every triangle into four), keeping the periodic sides and the tags.

    A refined family is nested and keeps the angles of the coarse mesh, which is what an
    observed order of convergence on an unstructured mesh needs.

    Parameters
    ----------
    domain : Domain
    times : int
        How many times to refine.

    Returns
    -------
    Domain
    """
    source = f"{domain.source}, refined {times}x"
    for _ in range(times):
        mesh = domain.mesh
        n = mesh.p.shape[1]
        fine = MeshTri(mesh.p, mesh.t).refined()  # nodes: the old ones, then one per facet midpoint
        tagged: dict[str, np.ndarray] = {}
        for tag, facets in domain.boundaries.items():
            if len(facets):
                e, mid = mesh.facets[:, facets], n + np.asarray(facets)
                tagged[tag] = np.hstack([np.stack([e[0], mid]), np.stack([mid, e[1]])]).T
        domain = _make_domain(fine, tagged, domain.periodic, source)
    return domain


def load(path: str, periodic: str = "") -> Domain:
    """Read a triangle mesh (any meshio format; gmsh physical names give the boundary tags).

    ``periodic``: directions ("x", "y", "xy") in which the bounding-box sides are identified.

    Parameters
    ----------
    path : str
        The mesh file.
    periodic : str
        The periodic directions.

    Returns
    -------
    Domain
    """

    if not os.path.isfile(path):
        raise MeshError(f"mesh file not found: {path}")
    try:
        m = read_quietly(path)
    except (Exception, SystemExit) as exc:  # meshio raises a zoo of types, and exits on some files
        raise MeshError(f"cannot read mesh file {path}: {type(exc).__name__}: {exc}") from None
    kinds = {c.type for c in m.cells}
    if "triangle" not in kinds:
        raise MeshError(f"{path}: no linear triangles (element types found: {sorted(kinds) or 'none'})")
    bad = kinds - {"triangle", "line", "vertex"}
    if bad:
        raise MeshError(f"{path}: unsupported element types {sorted(bad)}; only linear triangles are supported")
    if m.points.shape[1] > 2 and np.abs(m.points[:, 2]).max() > 1e-12 * max(1.0, np.abs(m.points).max()):
        raise MeshError(f"{path}: the mesh is not planar (z != 0)")
    tri = np.vstack([c.data for c in m.cells if c.type == "triangle"])
    used, t = np.unique(tri, return_inverse=True)
    t = t.reshape(tri.shape)
    renum = np.full(len(m.points), -1)
    renum[used] = np.arange(len(used))
    p = m.points[used, :2]

    names = {int(v[0]): k for k, v in m.field_data.items() if len(v) > 1 and int(v[1]) == 1}
    found: dict[str, list] = {}
    phys = m.cell_data.get("gmsh:physical")
    for i, c in enumerate(m.cells):
        if c.type != "line":
            continue
        if phys is None:
            raise MeshError(f"{path}: line elements carry no physical tags")
        for tag_id in np.unique(phys[i]):
            name = names.get(int(tag_id), str(int(tag_id)))
            if name not in BOUNDARY_TAGS:
                raise MeshError(f"{path}: unknown boundary tag {name!r}; expected one of {BOUNDARY_TAGS}")
            edges = renum[c.data[phys[i] == tag_id]]
            if (edges < 0).any():
                raise MeshError(f"{path}: boundary tag {name!r} has edges off the triangulation")
            found.setdefault(name, []).append(edges)
    tagged = {k: np.vstack(v) for k, v in found.items()}
    mesh = _oriented_mesh(p, t, path)
    return _make_domain(mesh, tagged, periodic, source=os.path.basename(path))


# --- internals --------------------------------------------------------------------------------

def from_settings(m) -> Domain:
    """The domain a ``[mesh]`` section (settings.MeshSettings) describes; errors name its keys.

    Parameters
    ----------
    m : MeshSettings

    Returns
    -------
    Domain
    """
    sides = {s: getattr(m, s) for s in SIDES}
    try:
        if m.kind == "rectangle":
            dom = rectangle(m.Lx, m.Ly, m.dx, m.dy or None, **sides)
        elif m.kind == "unstructured":
            dom = gmsh_rectangle(m.Lx, m.Ly, m.dx, **sides)
        else:
            dom = load(m.file, periodic=m.periodic)
    except MeshArgumentError as exc:
        raise MeshError(exc.render(lambda name: "mesh." + ("dx" if name == "size" else name))) from None
    if m.refine:
        try:
            check_size(dom.nodes * 4.0**m.refine, "mesh.refine")
        except MeshArgumentError as exc:
            raise MeshError(exc.render(lambda name: name)) from None
        dom = refined(dom, m.refine)
    return dom


def _sides(sides: dict) -> dict:
    out = {s: sides.pop(s, "periodic") for s in SIDES}
    if sides:
        raise MeshError(f"unknown mesh side(s) {sorted(sides)}; expected {SIDES}")
    for s, v in out.items():
        if v not in BOUNDARY_TAGS + ("periodic",):
            raise MeshArgumentError("{" + s + "} must be one of {k}, got {v!r}", s, k=BOUNDARY_TAGS + ("periodic",),
                                    v=v)
    for a, b in (("left", "right"), ("bottom", "top")):
        if (out[a] == "periodic") != (out[b] == "periodic"):
            raise MeshArgumentError("{" + a + "} and {" + b + "} must both be periodic or neither ({va!r}, {vb!r})",
                                    a, b, va=out[a], vb=out[b])
    return out


def _domain_from_sides(mesh: MeshTri, sides: dict, source: str) -> Domain:
    periodic = ("x" if sides["left"] == "periodic" else "") + ("y" if sides["bottom"] == "periodic" else "")
    if periodic == "xy":  # no tagged side, and every boundary facet periodic by construction
        return _make_domain(mesh, {}, periodic, source, check_boundary=False)
    x0, x1 = mesh.p[0].min(), mesh.p[0].max()
    y0, y1 = mesh.p[1].min(), mesh.p[1].max()
    tol = 1e-9 * max(x1 - x0, y1 - y0)
    mid = mesh.p[:, mesh.facets].mean(1)
    bf = mesh.boundary_facets()
    on = dict(left=np.abs(mid[0, bf] - x0) < tol, right=np.abs(mid[0, bf] - x1) < tol,
              bottom=np.abs(mid[1, bf] - y0) < tol, top=np.abs(mid[1, bf] - y1) < tol)
    found: dict[str, list] = {}
    for s in SIDES:
        if sides[s] != "periodic":
            found.setdefault(sides[s], []).append(mesh.facets[:, bf[on[s]]].T)
    tagged = {k: np.vstack(v) for k, v in found.items()}
    return _make_domain(mesh, tagged, periodic, source)


def _oriented_mesh(p: np.ndarray, t: np.ndarray, where: str) -> MeshTri:
    """Check element areas; a uniformly clockwise mesh is accepted, a mixed one is not."""
    area = 0.5 * jacobian(p.T, t.T)[3]  # signed
    scale = np.median(np.abs(area))
    degenerate = np.abs(area) <= 1e-10 * scale
    if degenerate.any():
        k = int(np.flatnonzero(degenerate)[0])
        raise MeshError(f"{where}: {degenerate.sum()} degenerate triangle(s) (zero area),"
                        f" first is element {k} at {p[t[k, 0]]}")
    if (area < 0).any() and (area > 0).any():
        k = int(np.flatnonzero(area < 0 if (area < 0).sum() < (area > 0).sum() else area > 0)[0])
        raise MeshError(f"{where}: inverted triangle(s) (orientation differs from its neighbours),"
                        f" first is element {k} at {p[t[k, 0]]}")
    return MeshTri(np.ascontiguousarray(p.T, dtype=float), np.ascontiguousarray(t.T))


def _make_domain(mesh: MeshTri, tagged: dict, periodic: str, source: str, check_boundary: bool = True) -> Domain:
    if set(periodic) - set("xy"):
        raise MeshError(f"mesh.periodic must be made of 'x' and 'y', got {periodic!r}")
    p = mesh.p
    x0, x1, y0, y1 = p[0].min(), p[0].max(), p[1].min(), p[1].max()
    tol = 1e-8 * max(x1 - x0, y1 - y0)
    dof = periodic_dof_map(p, periodic, (x0, x1, y0, y1), tol, source)
    if not check_boundary:
        return Domain(mesh=mesh, dof=dof, periodic="".join(d for d in "xy" if d in periodic),
                      boundaries={k: np.zeros(0, dtype=int) for k in BOUNDARY_TAGS}, source=source)

    # Boundary facets: tagged by the file, or periodic, and nothing else.
    bf = mesh.boundary_facets()
    fkeys = edge_keys(mesh.facets[:, bf].T, p.shape[1])
    order = np.argsort(fkeys)
    tag_of = np.full(len(bf), "", dtype=object)
    boundaries = {}
    for name, edges in tagged.items():
        keys = edge_keys(edges, p.shape[1])
        pos = np.searchsorted(fkeys, keys, sorter=order)
        pos = np.minimum(pos, len(bf) - 1)
        hit = fkeys[order[pos]] == keys
        if not hit.all():
            raise MeshError(f"{source}: {(~hit).sum()} edge(s) tagged {name!r} are not on the boundary")
        idx = order[pos]
        tag_of[idx] = name
        boundaries[name] = np.sort(bf[idx])
    mid = p[:, mesh.facets[:, bf]].mean(1)
    is_periodic = np.zeros(len(bf), bool)
    if "x" in periodic:
        is_periodic |= (np.abs(mid[0] - x0) < tol) | (np.abs(mid[0] - x1) < tol)
    if "y" in periodic:
        is_periodic |= (np.abs(mid[1] - y0) < tol) | (np.abs(mid[1] - y1) < tol)
    clash = is_periodic & (tag_of != "")
    if clash.any():
        k = int(np.flatnonzero(clash)[0])
        raise MeshError(f"{source}: facet at {mid[:, k]} is tagged {tag_of[k]!r} but lies on a periodic side")
    untagged = ~is_periodic & (tag_of == "")
    if untagged.any():
        k = int(np.flatnonzero(untagged)[0])
        raise MeshError(f"{source}: {untagged.sum()} boundary facet(s) without a tag (wall/inflow/outflow),"
                        f" e.g. at ({mid[0, k]:g}, {mid[1, k]:g})")
    mesh = mesh.with_boundaries({k: v for k, v in boundaries.items()})
    return Domain(mesh=mesh, dof=dof, periodic="".join(d for d in "xy" if d in periodic),
                  boundaries={k: boundaries.get(k, np.zeros(0, dtype=int)) for k in BOUNDARY_TAGS},
                  source=source)
