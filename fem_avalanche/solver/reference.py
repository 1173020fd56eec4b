"""The plain scikit-fem assembly of the same F, dF/du and lumped mass as ``assembly.P1System``:
``skfem.asm`` of ``model.weak_forms`` on the unfolded mesh with the scheme's quadrature rules,
restricted to the periodic dofs (P^T K P). Slow and simple: the reference the fast assembly is
tested against."""
from __future__ import annotations

import numpy as np
from skfem import CellBasis, ElementTriP1, FacetBasis, asm

from ..config.settings import SchemeSettings
from ..meshing.domain import Domain
from .assembly import Blocks
from .model import CENTROID_RULE, MIDPOINT_RULE, VERTEX_RULE, Parameters, weak_forms


def reference_evaluate(domain: Domain, params: Parameters, u: np.ndarray, jacobian: bool = True,
                       fields: dict | None = None, scheme: SchemeSettings | None = None):
    """The same F and dF/du assembled the plain way: ``skfem.asm`` of ``model.weak_forms`` on the
    unfolded mesh, then restricted to periodic dofs, ``P^T K P``; the reaction by the vertex rule,
    or (``scheme.reaction = "gauss"``) by scikit-fem's rule of degree ``scheme.gauss_degree``, and
    the transport at the centroid or (``scheme.mobility = "gauss"``) by that rule (None: the
    default scheme). Slow; for tests."""
    scheme = SchemeSettings() if scheme is None else scheme
    reaction, mobility, degree = scheme.reaction, scheme.mobility, scheme.gauss_degree
    forms = weak_forms(params)
    mesh, P, n = domain.mesh, domain.P, domain.ndof
    h, A = P @ u[:n], P @ u[n:]
    bc = (CellBasis(mesh, ElementTriP1(), intorder=degree) if mobility == "gauss"
          else CellBasis(mesh, ElementTriP1(), quadrature=CENTROID_RULE))
    bv = (CellBasis(mesh, ElementTriP1(), intorder=degree) if reaction == "gauss"
          else CellBasis(mesh, ElementTriP1(), quadrature=VERTEX_RULE))
    wc = dict(h=bc.interpolate(h), A=bc.interpolate(A))
    wv = dict(h=bv.interpolate(h), A=bv.interpolate(A))
    for name, values in (fields or {}).items():  # P1 fields: at the quadrature points
        wc[name], wv[name] = bc.interpolate(P @ values), bv.interpolate(P @ values)
    if fields and "phi" in fields and mobility == "gauss":  # the transport's 1/phi: the centroid's
        centroid = CellBasis(mesh, ElementTriP1(), quadrature=CENTROID_RULE).interpolate(P @ fields["phi"])
        wc["phi"] = np.broadcast_to(np.asarray(centroid), np.asarray(wc["h"]).shape)
    Fh = asm(forms.transport, bc, **wc)
    FA = asm(forms.reaction_A, bv, **wv)
    out = domain.boundaries.get("outflow", [])
    if len(out):
        bf = FacetBasis(mesh, ElementTriP1(), facets=out, quadrature=MIDPOINT_RULE)
        wf = dict(h=bf.interpolate(h), A=bf.interpolate(A))
        Fh = Fh + asm(forms.outflow, bf, **wf)
    F = np.concatenate([P.T @ Fh, P.T @ FA])
    if not jacobian:
        return F, None
    hh = asm(forms.transport_dh, bc, **wc)
    hA = asm(forms.transport_dA, bc, **wc)
    if len(out):
        hh = hh + asm(forms.outflow_dh, bf, **wf)
        hA = hA + asm(forms.outflow_dA, bf, **wf)
    Ah = asm(forms.reaction_dh, bv, **wv)
    AA = asm(forms.reaction_dA, bv, **wv)
    r = lambda K: (P.T @ K @ P).tocsr()
    return F, Blocks(r(hh), r(hA), r(Ah), r(AA))


def reference_mass(domain: Domain) -> np.ndarray:
    """Lumped mass: the vertex rule applied to int u v."""
    bv = CellBasis(domain.mesh, ElementTriP1(), quadrature=VERTEX_RULE)
    M = asm(weak_forms(Parameters()).mass, bv)
    return np.asarray((domain.P.T @ M @ domain.P).sum(1)).ravel()
