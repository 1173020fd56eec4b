"""Fast P1 assembly of the model's weak forms (model.py) in periodic DOF space.

For P1 every integral in ``model.weak_forms`` reduces, element by element, to a few products of
constant gradients with coefficients taken at the centroid or the vertices. Everything that does
not depend on the state is built once: element gradients and areas, the sparsity pattern of the
node graph (shared by all four Jacobian blocks), and the position in the CSR data array of every
element-local entry. A Jacobian assembly is then a few compiled passes that sum the element
entries onto that pattern (kernels.py), instead of scikit-fem's COO->CSR conversion. The tests
check it against ``skfem.asm`` of the forms themselves (``reference``).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, cast

import numpy as np
import scipy.sparse as sp
from skfem.quadrature import get_quadrature
from skfem.refdom import RefTri

from ..config.settings import SchemeSettings
from ..meshing.domain import Domain
from ..meshing.geometry import areas, jacobian
from ..parallel import parallel_rows, threads_for
from .kernels import (
    block_matvec,
    csr_matvec,
    element_terms,
    gathered_sums,
    gauss_assembly,
    reaction_nodal,
    row_scaled,
    scattered_sums,
    slot_entries,
    transport_blocks,
)
from .model import Parameters, mobility, reaction_split
from .owned import WHOLE


@dataclass
class Blocks:
    """The 2x2 block Jacobian dF/du, four CSR matrices on one sparsity pattern."""

    hh: sp.csr_matrix
    hA: sp.csr_matrix
    Ah: sp.csr_matrix
    AA: sp.csr_matrix
    owner: Any = None  # a distributed mesh's layout (petsc.Layout): which rank's rows are right

    @property
    def n(self) -> int:
        return self.hh.shape[0]

    def matvec(self, x: np.ndarray) -> np.ndarray:
        n = self.n
        xh, xA = x[:n], x[n:]
        K = self.hh
        if parallel_rows(n) and all(_same_arrays(L.indices, K.indices) and _same_arrays(L.indptr, K.indptr)
                                    for L in (self.hA, self.Ah, self.AA)):
            # P1System's blocks share one pattern: one threaded pass (scipy's is serial, and on
            # one thread the faster one)
            return block_matvec(K.indptr, K.indices, K.data, self.hA.data, self.Ah.data, self.AA.data, xh, xA)
        return np.concatenate([self.hh @ xh + self.hA @ xA, self.Ah @ xh + self.AA @ xA])

    def full(self) -> sp.csr_matrix:
        return sp.bmat([[self.hh, self.hA], [self.Ah, self.AA]], format="csr")


def csr_dot(K: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """K x: on numba's threads for a large K (kernels.csr_matvec, scipy's bits), else scipy's."""
    if parallel_rows(K.shape[0]):
        return csr_matvec(K.indptr, K.indices, K.data, x)
    return K @ x


def _same_arrays(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether a and b are the same memory (P1System's blocks are views of one pattern)."""
    return a.shape == b.shape and a.strides == b.strides and a.ctypes.data == b.ctypes.data


def lumped_mass(domain: Domain, area: np.ndarray | None = None) -> np.ndarray:
    """m_i = sum of |K| / 3 over the elements K at dof i: the vertex rule of int u v (``P1System.mass``;
    alone, for a mesh that is only being tried). ``area``: the element areas, if known."""
    p, t = domain.mesh.p, domain.mesh.t
    if area is None:
        area = areas(p, t)
    return np.bincount(domain.dof[t].ravel(), np.tile(area / 3.0, 3), minlength=domain.ndof)


def triangle_rule(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """scikit-fem's Gauss rule of this degree on the reference triangle: the P1 basis at its
    points, (3, nq), and its weights, (nq,) (summing to 1/2)."""
    X, W = get_quadrature(RefTri, degree)
    return np.array([1.0 - X[0] - X[1], X[0], X[1]]), W


class P1System:
    """Residual F(u) and Jacobian dF/du of the spatial operator for u = (h, A) on a Domain.

    Parameters
    ----------
    domain : Domain
    params : Parameters
    scheme : SchemeSettings, optional
        The discretization's rules (default: the default scheme).
    fields : dict, optional
        dof values of ``phi`` and ``delta0`` (a varying inclination).
    frame_velocity, frame_diffusion : float
        V and eps of a co-moving frame (F - V D_x u + eps K u; the soliton's relaxation).

    Attributes
    ----------
    n : int
        The dofs (u has 2n entries: h's, then A's).
    mass : ndarray
        The lumped mass of each dof.
    scheme : SchemeSettings
        The rules it was built with (the stepper's masses follow them).
    """

    def __init__(self, domain: Domain, params: Parameters, scheme: SchemeSettings | None = None, *,
                 fields: dict | None = None, frame_velocity: float = 0.0,
                 frame_diffusion: float = 0.0):
        """``scheme``: the discretization's choices (``SchemeSettings``; None: the default
        scheme), read here once: the reaction's rule ("nodal", the vertex rule, or "gauss" for
        int f v), the mobility's ("centroid" or "gauss" for int h^3 A+ (...) in the flux of h;
        1/phi: the centroid's), the degree of the "gauss" rules, and the masses, which the time
        stepper takes from here (``BDF2``), so that one scheme holds for every term.
        ``fields``: optional dof values of phi and delta0 (a varying inclination, fields.py).
        Long on purpose: everything a mesh allows to compute once (geometry, the CSR pattern and
        the slot order of its entries, the boundary facets' data) is computed here, in order."""
        self.domain, self.params = domain, params
        # a distributed mesh's Part (its rows of the owned dofs are complete), or the whole mesh
        self.space: Any = cast(Any, getattr(domain, "part", None) or WHOLE)
        self.scheme = scheme = SchemeSettings() if scheme is None else scheme
        reaction, mobility, gauss_degree = scheme.reaction, scheme.mobility, scheme.gauss_degree
        self.reaction, self.mobility, self.gauss_degree = reaction, mobility, gauss_degree
        self.gauss_phi, self.gauss_w = triangle_rule(gauss_degree)
        self.gauss = "gauss" in (reaction, mobility)  # F's and J's element terms by gauss_assembly
        # the mobility's rule there: the centroid is the one-point rule
        self._rule_g = (self.gauss_phi, self.gauss_w) if mobility == "gauss" else (np.full((3, 1), 1.0 / 3.0),
                                                                                     np.array([0.5]))
        # In a frame moving downhill at V, u_t gains +V u_x: F -> F - V D_x u + eps K u. Where
        # A = 0 that is pure advection, which central D_x carries with sawtooth noise reflected
        # from the outflow; eps = V dx / 2 (upwinding) damps it. Used only to relax to a soliton.
        self.frame_velocity, self.frame_diffusion = frame_velocity, frame_diffusion
        mesh = domain.mesh
        p, t = mesh.p, mesh.t
        self.n = n = domain.ndof
        self.t = td = domain.dof[t]  # (3, ne) dof connectivity

        # Everything element-wise is stored vertex-major, (..., ne), so that each kernel below
        # works on contiguous length-ne vectors.
        # Element geometry: gradients G[a, i, e] = d phi_a / d x_i on element e, areas.
        _, (j00, j10), (j01, j11), det = jacobian(p, t)  # columns of the element map's Jacobian
        inv_T = np.array([[j11, -j10], [-j01, j00]]) / det  # (J^-T)[i, j]
        ref = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
        self.G = np.einsum("aj,ije->aie", ref, inv_T)  # (3, 2, ne)
        self.area = 0.5 * np.abs(det)
        self.S_area = self.area * np.einsum("aie,bie->abe", self.G, self.G)  # |K| grad phi_a . grad phi_b
        fields = fields or {}
        # 1/phi at the centroid (mean of the nodal values of phi), and delta0 at the dofs
        self.inv_phi = (1.0 / fields["phi"][td].mean(0)) if "phi" in fields else 1.0 / params.phi
        self._inv_phi = np.atleast_1d(np.asarray(self.inv_phi, float))
        self.delta0 = fields.get("delta0")
        self._delta0 = np.atleast_1d(np.asarray(params.delta0 if self.delta0 is None else self.delta0, float))

        # Sparsity pattern of the dof graph and the scatter map of element-local entries (a, b, e).
        ne = td.shape[1]
        rows = np.broadcast_to(td[:, None, :], (3, 3, ne)).ravel()
        cols = np.broadcast_to(td[None, :, :], (3, 3, ne)).ravel()
        keys = rows.astype(np.int64) * n + cols
        # unique keys and each entry's place among them, from one sort (np.unique + searchsorted
        # is several times slower at a million elements)
        order = np.argsort(keys)
        sk = keys[order]
        new = np.empty(len(sk), bool)
        new[0], new[1:] = True, sk[1:] != sk[:-1]
        ukeys = sk[new]
        if len(keys) >= 2**31:
            raise ValueError(f"{ne} elements: more local entries than 32-bit slot indices address")
        self.pos = np.empty(len(keys), np.int32)  # half the memory traffic of int64 in the sums
        self.pos[order] = np.cumsum(new) - 1
        # the same sort lists each slot's local entries, for the threaded gather (kernels.py)
        self._starts = np.append(np.flatnonzero(new), len(sk)).astype(np.int64)
        self._entries = slot_entries(order, self.S_area)
        self.indices = (ukeys % n).astype(np.int32)
        self.indptr = np.searchsorted(ukeys // n, np.arange(n + 1)).astype(np.int32)
        self.nnz = len(ukeys)
        self.diag = np.searchsorted(ukeys, np.arange(n, dtype=np.int64) * (n + 1))
        self.rows = np.repeat(np.arange(n, dtype=np.int32), np.diff(self.indptr))
        self.vpos = td.ravel()  # (a, e) -> dof, for vertex-rule terms
        self._ventries = np.argsort(self.vpos, kind="stable")  # for gathered_sums: bincount's order
        self._vstarts = np.searchsorted(self.vpos[self._ventries], np.arange(n + 1)).astype(np.int64)

        self.mass = lumped_mass(domain, self.area)
        self.laplace = self._scatter(self.S_area)
        self._L = self._csr(self.laplace)
        # Vertex rule of int h_x v: (D_x h)_a = sum_K |K|/3 (h_x)_K. Since f is affine in h_x,
        # the lumped reaction is exactly m f0(A, h) + q(A) D_x h: nodal, no per-element work.
        self.Dx = self._csr(self._scatter(np.broadcast_to(
            (self.area / 3.0) * self.G[None, :, 0, :], (3, 3, ne))))

        # Outflow facets: endpoints (dofs), length and outward normal x-component.
        f = domain.boundaries.get("outflow", np.zeros(0, int))
        self.out = None
        if len(f):
            e = mesh.facets[:, f]
            d = p[:, e[1]] - p[:, e[0]]
            length = np.hypot(*d)
            normal = np.stack([d[1], -d[0]]) / length
            inward = p[:, t[:, mesh.f2t[0, f]]].mean(1) - p[:, e[0]]
            normal *= np.sign((normal * inward).sum(0)) * -1.0
            ed = domain.dof[e]
            fr = np.repeat(ed.T, 2, axis=1).ravel()
            fc = np.tile(ed.T, (1, 2)).ravel()
            self.out = dict(e=ed, w=0.5 * length * normal[0] * params.alpha,
                            pos=np.searchsorted(ukeys, fr.astype(np.int64) * n + fc))
            if self.space.distributed:  # the outflow: summed on the facets of owned cells, once
                mine = self.space.cells[mesh.f2t[0, f]]
                self.out.update(flux_e=ed[:, mine], flux_w=self.out["w"][mine])

        self.dirichlet = dn = domain.boundary_dofs("inflow").astype(np.int64)
        # no flux in or out (on any rank): total mass is conserved
        self.closed = self.space.all(not (len(dn) or len(f)))

    # -- helpers -------------------------------------------------------------------------------
    def _scatter(self, local: np.ndarray) -> np.ndarray:
        """The sums of element-local entries (a, b, e) on the pattern (np.bincount's, faster)."""
        return scattered_sums(self.pos, np.ascontiguousarray(local).reshape(-1), self.nnz)

    def _csr(self, data: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))

    def split(self, u):
        return u[: self.n], u[self.n:]

    # -- the operator --------------------------------------------------------------------------
    def residual(self, u: np.ndarray) -> np.ndarray:
        return self.evaluate(u, jacobian=False)[0]

    def evaluate(self, u: np.ndarray, jacobian: bool = True):
        """F(u) and, if asked, the Blocks of dF/du (before boundary conditions)."""
        p = self.params
        h, A = self.split(u)
        m, threaded, nodal = self.mass, parallel_rows(self.n), self.reaction != "gauss"
        if self.gauss:  # the Gauss rules' terms, summed in one pass (kernels.py)
            Fh, Fg, d_hh, d_hA, d_Ah, d_AA = gauss_assembly(
                h, A, self.t, self.G, self.area, p.alpha, self._inv_phi, self._delta0, p.beta, self._rule_g,
                (self.gauss_phi, self.gauss_w), self.pos, self.laplace, not nodal, jacobian)
        else:
            # g, g_h, g_A at the centroids; s[a, e] = |K| alpha (grad h . grad phi_a / phi - d_x phi_a),
            # the transport test weights (kernels.py)
            with threads_for(self.t.shape[1]):
                g, g_h, g_A, s = element_terms(h, A, self.t, self.G, self.area, p.alpha, self._inv_phi)
            if threaded:  # the same bits as scattered_sums, on numba's threads
                Fh = gathered_sums(self._vstarts, self._ventries, (g * s).ravel(), self.n)
            else:
                Fh = scattered_sums(self.vpos, (g * s).ravel(), self.n)  # np.bincount's bits, faster
        if nodal:
            if threaded:
                f0, f0_A, f0_h, q, q_A = reaction_nodal(A, h, self._delta0, p.beta)
            else:
                f0, f0_A, f0_h, q, q_A = reaction_split(A, h, p, self.delta0)
            Hx = csr_dot(self.Dx, h)
            FA = csr_dot(self._L, A) - (m * f0 + q * Hx)
        else:  # the Gauss rule needs no nodal values of f (nor h_x at the nodes)
            FA = csr_dot(self._L, A) - Fg
        if self.out is not None:
            o = self.out
            gf, gf_h, gf_A = mobility(h[o["e"]].mean(0), A[o["e"]].mean(0))
            Fh += np.bincount(o["e"].ravel(), np.tile(o["w"] * gf, 2), minlength=self.n)
        V, eps = self.frame_velocity, self.frame_diffusion
        if V:
            Fh += eps * (self._L @ h) - V * (self.Dx @ h)
            FA += eps * (self._L @ A) - V * (self.Dx @ A)
        F = np.concatenate([Fh, FA])
        if not jacobian:
            return F, None

        # Transport blocks: hh = mobility-weighted stiffness + (dg/dh_b) s_a with dh_c/dh_b = 1/3;
        # hA = (dg/dA_b) s_a, each entry computed in the slot it is summed into (kernels.py).
        if not self.gauss:
            with threads_for(self.t.shape[1]):
                d_hh, d_hA = transport_blocks(self._starts, *self._entries, s, (p.alpha * self.inv_phi) * g,
                                              g_h / 3.0, g_A / 3.0)
        # Reaction blocks, nodal: d(m f0 + q D_x h)/dh = diag(m f0_h) + diag(q) D_x, and
        # d/dA = diag(m f0_A + q_A D_x h).
        if nodal:
            d_Ah = row_scaled(self.indptr, -q, self.Dx.data) if threaded else -q[self.rows] * self.Dx.data
            d_Ah[self.diag] -= m * f0_h
            d_AA = self.laplace.copy()
            d_AA[self.diag] -= m * f0_A + q_A * Hx
        if self.out is not None:  # every local (a, b) entry of a facet is equal: d g_f / d u_b = g'/2
            d_hh += np.bincount(o["pos"], np.repeat(o["w"] * gf_h * 0.5, 4), minlength=self.nnz)
            d_hA += np.bincount(o["pos"], np.repeat(o["w"] * gf_A * 0.5, 4), minlength=self.nnz)
        if V:  # Dx and K share the node-graph pattern
            d_hh += eps * self.laplace - V * self.Dx.data
            d_AA += eps * self.laplace - V * self.Dx.data
        hh, hA, Ah, AA = (self._csr(d) for d in (d_hh, d_hA, d_Ah, d_AA))
        owner = self.space.layout if self.space.distributed else None
        return F, Blocks(hh, hA, Ah, AA, owner=owner)

    def boundary_fluxes(self, u: np.ndarray) -> tuple[float, float]:
        """Mass rates (inflow, outflow) at the state u, both >= 0 for material passing downhill.

        inflow = sum of the h-rows of F over the inflow (Dirichlet) dofs: the flux those held
        values feed in; outflow = <alpha h^3 A+ n_x, 1>_outflow. Since the transport rows sum to
        zero, d/dt int h = inflow - outflow holds for the discrete system up to the Newton residual.
        """
        inflow, V = 0.0, self.space
        if len(self.dirichlet):  # one residual evaluation; skipped on walled and periodic domains
            held = self.dirichlet[self.dirichlet < len(V.own(u[:self.n]))]  # the owned ones
            inflow = float(self.evaluate(u, jacobian=False)[0][held].sum())
        outflow = 0.0
        if self.out is not None:
            (h, A), e, w = self.split(u), self.out.get("flux_e", self.out["e"]), self.out.get("flux_w", self.out["w"])
            outflow = float(np.sum(2.0 * w * mobility(h[e].mean(0), A[e].mean(0))[0]))
        return V.sum(inflow), V.sum(outflow)

    def total_mass(self, u: np.ndarray) -> float:
        """int h dx (lumped and consistent mass agree on integrals of P1 functions)."""
        V = self.space
        return V.sum(V.own(self.mass) @ V.own(u[: self.n]))

    @cached_property
    def consistent_mass(self) -> sp.csr_matrix:
        """M_ij = int phi_i phi_j, exactly: |K|/12 (1 + delta_ab) per element, on the stiffness
        pattern (no extra non-zeros). Its row sums are the lumped ``mass``, so sum_i (M h)_i is
        the same total mass."""
        return self._csr(self._scatter(_element_mass(self.area)))


def _element_mass(area: np.ndarray) -> np.ndarray:
    """int_K phi_a phi_b = |K|/12 (1 + delta_ab): (3, 3, ne)."""
    return (area / 12.0)[None, None, :] * (1.0 + np.eye(3))[:, :, None]
