"""Adaptive meshes that follow the avalanche: a base mesh refined toward a size field, and the
conservative transfer of states between meshes.

Every adapted mesh is the *base* mesh refined anew (so coarsening is re-refining less), level by
level with scikit-fem's red-green-blue refinement (``MeshTri.refined(marked)``, which always
bisects an element's longest edge): it stays conforming, and a right isosceles triangle only
ever has right isosceles children, so a structured base mesh stays non-obtuse. An element T of
size h_T = sqrt(2 |T|) (the leg of a right isosceles triangle) is refined while

    h_T > 1.05 s(x_T),   s(x) = min(dx_max, min_z [dx_z + grading * max(0, d_z(x) - buffer)]),

over the fine zones z: the finest, of dx_fine = b / 2^k, adapt.dx_min rounded down to the sizes
the base mesh's cells (b) reach in k levels of refinement (the size the mesh's front cells really
have; ``Adapter.dx_fine``), and, where adapt.body_dx is set, the body's, of body_dx rounded down
likewise (``Adapter.dx_body``). d_z is the distance (periodic where the domain is) to the elements
zone z's criteria *mark*: fluidized ones (A > 1e-3 at a vertex) with |grad h| > grad_h or
|grad A| > grad_A, and those with A > A_above, for the finest; body_grad_h and body_grad_A for the
body (the fluidized layer behind the front's tip, which can take coarser cells than the tip).
The Lipschitz size field bounds the grading (neighbours differ by at most 2x). On a periodic
side the refinement's closure passes across the seam (``MeshTri.refined_tracked``): a split seam
facet splits its image, so the seam is refined like any interior line and both images carry the
same nodes. Boundary tags pass to the facets that lie on
a tagged base facet; new boundary nodes lie on the straight base facets (a curved wall keeps the
base mesh's polygon). The adapted mesh's nodes and elements are then put in an order with
locality (``meshtri.renumbered``; what it gains: docs/performance.md).

The size field also keeps, where asked (``keep_sizes``), the sizes at which a coarsening would
have changed the fields by more than adapt.transfer_tol (the transfer of states: transfer.py).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from .. import ranks
from ..config.settings import AdaptSettings
from ..errors import SolveError
from ..parallel import workers
from .domain import Domain, MeshError, _make_domain, check_size, from_settings
from .geometry import areas, gradients
from .meshtri import MeshTri, renumbered

FLUIDIZED = 1e-3  # A above which an element counts as moving
MAX_LEVEL_PASSES = 40  # refinement passes per adaptation (two per halving of the size)


class AdaptError(SolveError):
    """The adaptive mesh cannot be made (too large); the run stops with its state saved."""


def square_size(Lx: float, Ly: float, dx_max: float) -> float:
    """The largest size <= dx_max that divides both Lx and Ly (square base cells, so that every
    refined triangle stays right isosceles), or dx_max if there is none with up to 64x the cells."""
    n0 = max(1, int(np.ceil(Ly / dx_max - 1e-9)))
    for ny in range(n0, 64 * n0 + 1):
        nx = Lx * ny / Ly
        if abs(nx - round(nx)) < 1e-9 * nx:
            return Ly / ny
    return dx_max


def element_sizes(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """h_T = sqrt(2 |T|): the leg of a right isosceles triangle, about the side of an equilateral one."""
    return np.sqrt(2.0 * areas(p, t))


def element_gradients(p: np.ndarray, t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """|grad f| of the P1 field f (nodal values) on each element."""
    return np.hypot(*gradients(p, t, f))


@njit(cache=True)
def _any_marked(p, t, elements, h, A, A_above, grad_h, grad_A):
    """Whether ``Adapter.marks`` marks any of the elements: the same tests, in the same floating
    point operations as ``element_gradients``, stopping at the first (one pass, no temporaries)."""
    for k in elements:
        i, j, m = t[0, k], t[1, k], t[2, k]
        a_el = max(A[i], max(A[j], A[m]))
        if A_above > 0 and a_el > A_above:
            return True
        if a_el <= FLUIDIZED:
            continue
        bx, by = p[0, j] - p[0, i], p[1, j] - p[1, i]
        cx, cy = p[0, m] - p[0, i], p[1, m] - p[1, i]
        det = bx * cy - cx * by
        for limit, f in ((grad_h, h), (grad_A, A)):
            if limit > 0:
                gx = ((f[j] - f[i]) * cy - (f[m] - f[i]) * by) / det
                gy = ((f[m] - f[i]) * bx - (f[j] - f[i]) * cx) / det
                if math.hypot(gx, gy) > limit:
                    return True
    return False


def base_domain(mesh_settings, adapt: AdaptSettings) -> Domain:
    """The base of an adaptive run: the ``[mesh]`` rectangle with square cells of about dx_max
    (``square_size``), gmsh's rectangle at dx_max, or the file's mesh."""


    m = mesh_settings
    if m.kind == "rectangle":
        m = dataclasses.replace(m, dx=square_size(m.Lx, m.Ly, adapt.dx_max), dy=0.0)
    elif m.kind == "unstructured":
        m = dataclasses.replace(m, dx=adapt.dx_max)
    return from_settings(m)


class Adapter:
    """Makes adapted meshes of one base domain (``adapted``) and says when one is due (``due``).

    Parameters
    ----------
    base : Domain
        The base mesh every adapted one refines.
    settings : AdaptSettings
        The ``[adapt]`` section.

    Attributes
    ----------
    dx_fine : float
        ``settings.dx_min`` rounded down to the base cell / 2^levels: the front cells' size.
    dx_body : float or None
        ``settings.body_dx`` rounded down likewise: the body zone's cells (None: one zone).
    levels : int
        The refinement levels below the base.
    adaptations : int
        Meshes made so far.
    """

    # (domain, its elements farther than trigger x buffer from the finest zone, and from any)
    _safe: tuple[Domain, np.ndarray, np.ndarray] | None

    def __init__(self, base: Domain, settings: AdaptSettings):
        self.base, self.s = base, settings
        x0, x1, y0, y1 = base.bbox
        self.origin = np.array([x0, y0])
        ext = np.array([x1 - x0, y1 - y0])
        # cKDTree's toroidal box: the period in a periodic direction, room enough in the others
        self.box = np.array([ext[k] if d in base.periodic else 4.0 * ext[k] + 1.0 for k, d in enumerate("xy")])
        self.base_size = float(np.median(element_sizes(base.mesh.p, base.mesh.t)))
        self.levels = self._levels(settings.dx_min)
        self.dx_fine = self.base_size / 2**self.levels  # what dx_min becomes on this base
        self.dx_body = self._rounded(settings.body_dx) if settings.body_dx else None
        self.core = None  # marked-element centroids the current mesh was made for
        self.keep = np.zeros((3, 0))  # (x, y, size): where a coarsening would change the fields too much
        self.adaptations = 0
        self._tags = self._base_tag_segments()
        self.pieces: Any = None  # a distributed mesh's maker of this rank's piece (solver/adapted.py)

    # -- when -------------------------------------------------------------------------------
    def marks(self, domain: Domain, u: np.ndarray, body: bool = False) -> np.ndarray:
        """The elements the finest zone's criteria mark (a mask); ``body``: the body zone's."""
        s, mesh, n = self.s, domain.mesh, domain.ndof
        h, A = u[:n][domain.dof], u[n:][domain.dof]
        p, t = mesh.p, mesh.t
        A_el = A[t].max(0)
        A_above, grad_h, grad_A = (0.0, s.body_grad_h, s.body_grad_A) if body else (s.A_above, s.grad_h, s.grad_A)
        # Gradients count where the layer is fluidized: a static deposit does not move, whatever
        # its roughness (initial noise would otherwise mark it at every level of refinement).
        fluid = A_el > FLUIDIZED
        mark = A_el > A_above if A_above > 0 else np.zeros(t.shape[1], bool)
        e = np.flatnonzero(fluid)  # the gradients only where they can mark
        for limit, f in ((grad_h, h), (grad_A, A)):
            if limit > 0 and len(e):
                mark[e[element_gradients(p, t[:, e], f) > limit]] = True
        return mark

    def marked(self, domain: Domain, u: np.ndarray) -> np.ndarray:
        """(3, k): centroid x, y and the zone's size (dx_fine or dx_body) of the elements the
        criteria mark (on a distributed mesh, every rank's: each marks its own cells)."""
        p, t = domain.mesh.p, domain.mesh.t
        fine = self.marks(domain, u)
        size = np.where(fine, self.dx_fine, np.inf)
        if self.dx_body is not None:
            size[~fine & self.marks(domain, u, body=True)] = self.dx_body
        mark = np.isfinite(size)
        part = getattr(domain, "part", None)
        if part is not None:
            mark &= part.cells
        core = np.vstack([p[:, t[:, mark]].mean(1), size[mark]])
        return core if part is None else np.concatenate(part.mpi.allgather(core), axis=1)

    def due(self, domain: Domain, u: np.ndarray, steps_since: int) -> bool:
        """Whether to adapt now: every ``interval`` steps, or (automatic) when a marked element lies
        farther than trigger x buffer from those the mesh was made for."""
        if self.s.interval:
            return steps_since >= self.s.interval
        if self.core is None or not self.core.shape[1]:
            return self.marked(domain, u).shape[1] > 0
        # Which elements of this mesh lie within trigger x buffer of the core is fixed until the
        # next adaptation: found once, so that each step looks only at the elements outside.
        # The finest zone's criteria are checked against its own points, the body's against any.
        if self._safe is None or self._safe[0] is not domain:
            x = self._wrap(domain.mesh.p[:, domain.mesh.t].mean(1)).T
            near = {size: np.isfinite(tree.query(x, distance_upper_bound=self.s.trigger * self.s.buffer,
                                                  workers=workers())[0]) for tree, size in self._zones}
            fine = near.get(self.dx_fine, np.zeros(len(x), bool))
            anywhere = np.logical_or.reduce(list(near.values()))
            self._safe = (domain, np.flatnonzero(~fine), np.flatnonzero(~anywhere))
        s, n = self.s, domain.ndof
        h, A = u[:n][domain.dof], u[n:][domain.dof]
        checks = [(self._safe[1], s.A_above, s.grad_h, s.grad_A)]
        if self.dx_body is not None:
            checks.append((self._safe[2], 0.0, s.body_grad_h, s.body_grad_A))
        found = False
        for outside, A_above, grad_h, grad_A in checks:
            if ranks.size() > 1 and getattr(domain, "part", None) is None:
                # a replicated mesh: each rank looks at its share, and they agree
                outside = np.array_split(outside, ranks.size())[ranks.rank()]
            found = found or bool(_any_marked(domain.mesh.p, domain.mesh.t, outside, h, A, float(A_above),
                                              float(grad_h), float(grad_A)))
        return ranks.any_rank(found)

    @property
    def core(self) -> np.ndarray | None:
        return self._core

    @core.setter
    def core(self, core: np.ndarray | None) -> None:
        self._core = core
        self._zones = self.zones_of(core) if core is not None else ()
        self._safe = None

    @property
    def core_zones(self) -> tuple:
        """``zones_of(core)``: the size field's fine zones of the current mesh."""
        return self._zones

    def zones_of(self, core: np.ndarray) -> tuple:
        """The fine zones of the marked points ``core`` (3, k; ``marked``): a k-d tree of each
        zone's points and its size, ((tree, size), ...), the finest first; () if none."""
        return tuple((self._tree(core[:2, core[2] == size]), float(size)) for size in np.unique(core[2]))

    @property
    def keep(self) -> np.ndarray:
        return self._keep

    @keep.setter
    def keep(self, keep: np.ndarray) -> None:
        self._keep = np.asarray(keep, float).reshape(3, -1)
        self._keep_tree = self._tree(self._keep[:2]) if self._keep.shape[1] else None

    def keep_sizes(self, pts: np.ndarray, sizes: np.ndarray) -> None:
        """From now on, the mesh is nowhere coarser than ``sizes`` at the points (2, k), graded around them."""
        self.keep = np.concatenate([self.keep, np.vstack([pts, sizes])], axis=1)

    # -- how --------------------------------------------------------------------------------
    def target(self, pts: np.ndarray, zones: tuple) -> np.ndarray:
        """The size field s at the points (2, k), for the fine ``zones`` (``zones_of``) and the
        kept sizes (``keep_sizes``)."""
        s = self.s
        coarse = max(s.dx_max, self.base_size)
        out = np.full(pts.shape[1], coarse)
        if not pts.shape[1]:
            return out
        for tree, size in zones:
            far = s.buffer + (coarse - size) / s.grading
            d, _ = tree.query(self._wrap(pts).T, distance_upper_bound=far, workers=workers())
            near = np.isfinite(d)
            out[near] = np.minimum(out[near], size + s.grading * np.maximum(0.0, d[near] - s.buffer))
        if self._keep_tree is not None:  # s <= size_k + grading d_k at the nearest kept point k
            reach = (coarse - self.keep[2].min()) / s.grading
            d, k = self._keep_tree.query(self._wrap(pts).T, distance_upper_bound=reach, workers=workers())
            near = np.isfinite(d)
            out[near] = np.minimum(out[near], self.keep[2, k[near]] + s.grading * d[near])
        return out

    def adapted(self, domain: Domain, u: np.ndarray, again: bool = False) -> Domain:
        """A new mesh made for the state u (dof values on ``domain``): the base refined to the size
        field. ``again``: remade for the same marked elements as the last one (after ``keep_sizes``)."""
        core = self.core if again and self.core is not None else self.marked(domain, u)
        zones = self.zones_of(core)  # once for all the passes
        if self.pieces is not None:  # distributed: this rank's piece of that mesh
            self.core = core
            self.adaptations += 0 if again else 1
            return self.pieces.make(zones)
        mesh = self.refined_to(MeshTri(self.base.mesh.p, self.base.mesh.t), zones)
        self.core = core
        self.adaptations += 0 if again else 1
        if mesh.t.shape[1] == self.base.mesh.t.shape[1]:  # not refined: the base mesh, in its own order
            return self.domain_of(mesh.p, mesh.t)
        p, t, _ = renumbered(mesh)
        return self.domain_of(p, t)

    def refined_to(self, mesh: MeshTri, zones: tuple, across: bool = True,
                   partial: bool = False) -> MeshTri:
        """``mesh`` (the base, or a part of it) refined until no element is coarser than the size
        field of the fine ``zones`` (``zones_of``); ``across``: the closure passes across the
        periodic seams; ``partial``: ``mesh`` is a part of the base, and crosses the seam facets
        whose both images it holds."""
        return self.refined_from(mesh, zones, across, partial)[0]

    def refined_from(self, mesh: MeshTri, zones: tuple, across: bool = True,
                     partial: bool = False) -> tuple[MeshTri, np.ndarray]:
        """``refined_to``, and the element of ``mesh`` each element of the refined mesh lies in."""
        limit = self.s.max_nodes
        parent = np.arange(mesh.t.shape[1])
        for _ in range(MAX_LEVEL_PASSES):
            p, t = mesh.p, mesh.t
            hT = element_sizes(p, t)
            # elements already at the finest size cannot be marked: the size field is asked
            # only for the others (most of the elements, in the fine band, are not)
            e = np.flatnonzero(hT > 1.05 * self.dx_fine)
            mark = np.zeros(t.shape[1], bool)
            mark[e] = hT[e] > 1.05 * np.maximum(self.target(p[:, t[:, e]].mean(1), zones), self.dx_fine)
            if not mark.any():
                break
            if p.shape[1] + 1.5 * mark.sum() > limit:  # each refined element adds about 1.5 nodes
                raise AdaptError(f"the adaptive mesh would have more than adapt.max_nodes = {limit} nodes;"
                                 " raise it, or coarsen adapt.dx_min or the criteria")
            check_size(p.shape[1] + 1.5 * mark.sum(), "adapt.dx_min")
            pairs = self._seam_pairs(mesh, partial) if across and self.base.periodic else None
            mesh, came = mesh.refined_tracked(np.flatnonzero(mark), pairs)  # ``refine``, with the parents
            parent = parent[came]
        return mesh, parent

    def save(self) -> dict:
        """The checkpoint's arrays of the adapter: the kept sizes, the marked centroids the
        current mesh was made for, and the count of adaptations."""
        return dict(adapt_keep=self.keep, adapt_count=self.adaptations,
                    adapt_core=self.core if self.core is not None else np.zeros((3, 0)))

    def restore(self, ck: dict) -> None:
        """Take back what ``save`` wrote (a checkpoint from before the body zone holds the
        centroids only: all of the finest zone)."""
        core = np.asarray(ck["adapt_core"], float)
        if core.shape[0] == 2:
            core = np.vstack([core, np.full(core.shape[1], self.dx_fine)])
        self.core, self.keep, self.adaptations = core, ck["adapt_keep"], int(ck["adapt_count"])

    def domain_of(self, p: np.ndarray, t: np.ndarray) -> Domain:
        """The Domain of an adapted mesh (p, t): periodic map and the base's boundary tags."""
        mesh = MeshTri(np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(t))
        source = f"{self.base.source}, adapted to dx {self.dx_fine:g} ({p.shape[1]} nodes)"
        base = self.base
        if base.periodic == "xy":
            return _make_domain(mesh, {}, "xy", source, check_boundary=False)
        return _make_domain(mesh, self._inherit_tags(mesh), base.periodic, source)

    # -- internals --------------------------------------------------------------------------
    def _levels(self, size: float) -> int:
        # a base a few per cent off dx_max (a rectangle's rounding) does not cost a level
        return max(0, int(np.ceil(np.log2(self.base_size / size) - 0.05)))

    def _rounded(self, size: float) -> float:
        """``size`` rounded down to the base cell / 2^k."""
        return self.base_size / 2**self._levels(size)

    def _wrap(self, pts: np.ndarray) -> np.ndarray:
        return np.mod(pts - self.origin[:, None], self.box[:, None])

    def _tree(self, pts: np.ndarray) -> cKDTree:
        return cKDTree(self._wrap(pts).T, boxsize=self.box)

    def refine(self, mesh: MeshTri, mark: np.ndarray, partial: bool = False) -> MeshTri:
        """mesh.refined(marked), with the closure across the periodic seams
        (``MeshTri.refined_tracked``), so that both images of a seam carry the same nodes."""
        pairs = self._seam_pairs(mesh, partial) if self.base.periodic else None
        return mesh.refined_tracked(np.flatnonzero(mark), pairs)[0]

    def _seam_pairs(self, mesh: MeshTri, partial: bool = False) -> np.ndarray:
        """(2, k): the facets on the low and the high side of each periodic seam, pair by pair.
        The sides match node for node (every Domain's do, and refining across keeps it);
        ``partial``: a part of the base, whose seam facets pair where both images are in it."""
        x0, x1, y0, y1 = self.base.bbox
        tol = 1e-8 * max(x1 - x0, y1 - y0)
        bf = mesh.boundary_facets()
        ends = mesh.p[:, mesh.facets[:, bf]]  # (2, 2, nb)
        pairs = []
        for k, lo, hi in ((0, x0, x1), (1, y0, y1)):
            if "xy"[k] not in self.base.periodic:
                continue
            sides = []
            for v in (lo, hi):
                on = np.flatnonzero((np.abs(ends[k] - v) < tol).all(0))
                mid = ends[1 - k][:, on].mean(0)
                order = np.argsort(mid)
                sides.append((bf[on[order]], mid[order]))
            (f_lo, c_lo), (f_hi, c_hi) = sides
            if partial:  # the facets whose image is there too (the midpoints match exactly)
                both = np.intersect1d(c_lo, c_hi)
                f_lo, c_lo = f_lo[np.isin(c_lo, both)], both
                f_hi, c_hi = f_hi[np.isin(c_hi, both)], both
            if len(c_lo) != len(c_hi) or np.abs(c_lo - c_hi).max(initial=0.0) > tol:
                raise MeshError(f"the periodic sides in {'xy'[k]} do not match facet for facet")
            pairs.append(np.array([f_lo, f_hi]))
        return np.concatenate(pairs, axis=1)

    def _base_tag_segments(self):
        segs, names = [], []
        m = self.base.mesh
        for tag, facets in self.base.boundaries.items():
            if len(facets):
                segs.append(m.p[:, m.facets[:, facets]])  # (2, 2, k)
                names += [tag] * len(facets)
        if not segs:
            return None
        segs = np.concatenate(segs, axis=2)
        return segs, np.array(names), cKDTree(segs.mean(1).T)

    def _inherit_tags(self, mesh: MeshTri) -> dict:
        """Tag each boundary facet of ``mesh`` that lies on a tagged base facet with its tag."""
        if self._tags is None:
            return {}
        segs, names, tree = self._tags
        bf = mesh.boundary_facets()
        e = mesh.facets[:, bf]
        mid = mesh.p[:, e].mean(1)
        k = min(8, segs.shape[2])
        _, cand = tree.query(mid.T, k=k)
        cand = cand.reshape(len(bf), k)
        a, b = segs[:, 0][:, cand], segs[:, 1][:, cand]  # (2, nf, k)
        ab = b - a
        s = np.clip(((mid[:, :, None] - a) * ab).sum(0) / (ab * ab).sum(0), 0.0, 1.0)
        dist = np.hypot(*(a + s * ab - mid[:, :, None]))
        best = dist.argmin(1)
        x0, x1, y0, y1 = self.base.bbox
        on = dist[np.arange(len(bf)), best] < 1e-8 * max(x1 - x0, y1 - y0)
        tag = names[cand[np.arange(len(bf)), best]]
        return {name: e[:, on & (tag == name)].T for name in np.unique(tag[on])}

