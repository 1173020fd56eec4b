"""The partial-fluidization model: parameters, pointwise coefficients and weak forms.

Strong form (x downhill, y across, units of grain size and order-parameter time)::

    h_t + div F = 0,      F = alpha h^3 A+ (e_x - grad h / phi)
    A_t = f(A, h, h_x) + lap A,
    f = lam0 A + c2 A^2 - (3/4) A^3,
    lam0 = delta - 1 - pi^2 / (4 h^2),  c2 = 8 (2 - delta) / (3 pi),  delta = delta0 + beta h_x

with A+ = max(A, 0) in the mobility, so that the diffusion of h is degenerate where A = 0 and a
round-off-negative A can never make it anti-diffusive. ``beta`` is used exactly as printed in the
paper (no hidden sign flip); docs/paper.md discusses its sign.

Spatial operator ``F(u)`` (u = (h, A), P1 test function v), written so that the semi-discrete
system reads ``M du/dt + F(u) = 0``::

    F_h(v) = int alpha h^3 A+ (grad h . grad v / phi - d_x v)  dx
             + int_outflow alpha h^3 A+ n_x v ds                      [edge-midpoint rule]
    F_A(v) = int grad A . grad v dx - int f(A, h, h_x) v dx

Quadrature is part of the method (``SchemeSettings``). The default takes the reaction and the
mobility by a Gauss rule (``gauss_degree``: 2, three points), and M consistent. The lumped scheme takes the
mobility at the element centroid, the reaction at the vertices and M lumped; with P1 on a
non-obtuse mesh its A-equation is an M-matrix, so A stays non-negative. A static deposit (A = 0)
stays exactly still with either.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from skfem import BilinearForm, LinearForm
from skfem.helpers import dot, grad

from ..config.settings import Parameters

C2_SLOPE = 8.0 / (3.0 * math.pi)  # c2 = C2_SLOPE * (2 - delta)


def mobility(h, A):
    """g = h^3 max(A, 0) and its partial derivatives (g_h, g_A)."""
    Ap = np.maximum(A, 0.0)
    return h**3 * Ap, 3.0 * h**2 * Ap, h**3 * (A > 0)


def reaction_split(A, h, p: Parameters, delta0=None):
    """f is affine in h_x: f(A, h, h_x) = f0(A, h) + h_x q(A), with f0 taken at delta = delta0
    and q = beta (A - 8/(3 pi) A^2). Returns (f0, df0/dA, df0/dh, q, dq/dA).
    ``delta0``: values at the points of A and h (a varying inclination), default p.delta0."""
    return reaction_terms(A, h, p.delta0 if delta0 is None else delta0, p.beta)


def reaction_terms(A, h, d0, beta):
    """``reaction_split`` with delta0 = d0 and beta as numbers (or arrays); numba compiles it too."""
    lam0 = d0 - 1.0 - math.pi**2 / (4.0 * h**2)
    c2 = C2_SLOPE * (2.0 - d0)
    f0 = A * (lam0 + A * (c2 - 0.75 * A))
    f0_A = lam0 + A * (2.0 * c2 - 2.25 * A)
    # h * h * h, not h**3.0: numpy's power and numba's pow() may differ in the last bit (numpy 2.4),
    # and the threaded and numpy paths of the assembly must agree bit for bit
    f0_h = (0.5 * math.pi**2) * A / (h * h * h)
    q = beta * A * (1.0 - C2_SLOPE * A)
    q_A = beta * (1.0 - 2.0 * C2_SLOPE * A)
    return f0, f0_A, f0_h, q, q_A


def reaction(A, h, hx, p: Parameters, delta0=None):
    """f(A, h, h_x) = lam0 A + c2 A^2 - 3/4 A^3 and its partials (f_A, f_h, f_hx)."""
    f0, f0_A, f0_h, q, q_A = reaction_split(A, h, p, delta0)
    return f0 + hx * q, f0_A + hx * q_A, f0_h, q


# --- weak forms (scikit-fem). These are the definition of the discretization; the fast P1
# kernels in assembly.py compute the same integrals and are tested against these.

@dataclass(frozen=True)
class WeakForms:
    """The residual F = (F_h, F_A) and its Jacobian blocks as scikit-fem forms: ``transport``
    (F_h's interior part) and its derivatives in h and A, ``outflow`` (the boundary flux of an
    outflow facet) and its derivatives, ``reaction_A`` (F_A) and its derivatives, ``mass``."""
    transport: LinearForm
    transport_dh: BilinearForm
    transport_dA: BilinearForm
    outflow: LinearForm
    outflow_dh: BilinearForm
    outflow_dA: BilinearForm
    reaction_A: LinearForm
    reaction_dA: BilinearForm
    reaction_dh: BilinearForm
    mass: BilinearForm


def weak_forms(p: Parameters) -> WeakForms:
    """Weak forms of F and of its Jacobian blocks dF/du, as scikit-fem forms.

    Fields passed as ``h``, ``A`` (DiscreteFields of the current state), and optionally ``phi``
    and ``delta0`` (a varying inclination; else the constants of p). Integrate each by its rule in the
    scheme (the lumped scheme: the centroid rule for ``transport*``, the vertex rule for
    ``reaction*`` and ``mass``; the default: a Gauss rule). Long on purpose:
    ten small forms that read like the equations, side by side.

    Parameters
    ----------
    p : Parameters

    Returns
    -------
    WeakForms
    """
    phi = lambda w: w["phi"] if "phi" in w else p.phi
    d0 = lambda w: w["delta0"] if "delta0" in w else None

    @LinearForm
    def transport(v, w):
        g, _, _ = mobility(w.h, w.A)
        return p.alpha * g * (dot(grad(w.h), grad(v)) / phi(w) - grad(v)[0])

    @BilinearForm
    def transport_dh(u, v, w):
        g, g_h, _ = mobility(w.h, w.A)
        return p.alpha * (g * dot(grad(u), grad(v)) / phi(w)
                          + g_h * u * (dot(grad(w.h), grad(v)) / phi(w) - grad(v)[0]))

    @BilinearForm
    def transport_dA(u, v, w):
        _, _, g_A = mobility(w.h, w.A)
        return p.alpha * g_A * u * (dot(grad(w.h), grad(v)) / phi(w) - grad(v)[0])

    @LinearForm
    def outflow(v, w):
        g, _, _ = mobility(w.h, w.A)
        return p.alpha * g * w.n[0] * v

    @BilinearForm
    def outflow_dh(u, v, w):
        _, g_h, _ = mobility(w.h, w.A)
        return p.alpha * g_h * w.n[0] * u * v

    @BilinearForm
    def outflow_dA(u, v, w):
        _, _, g_A = mobility(w.h, w.A)
        return p.alpha * g_A * w.n[0] * u * v

    @LinearForm
    def reaction_A(v, w):
        f, _, _, _ = reaction(w.A, w.h, grad(w.h)[0], p, d0(w))
        return dot(grad(w.A), grad(v)) - f * v

    @BilinearForm
    def reaction_dA(u, v, w):
        _, f_A, _, _ = reaction(w.A, w.h, grad(w.h)[0], p, d0(w))
        return dot(grad(u), grad(v)) - f_A * u * v

    @BilinearForm
    def reaction_dh(u, v, w):
        _, _, f_h, f_hx = reaction(w.A, w.h, grad(w.h)[0], p, d0(w))
        return -(f_h * u + f_hx * grad(u)[0]) * v

    @BilinearForm
    def mass(u, v, w):
        return u * v

    return WeakForms(transport=transport, transport_dh=transport_dh, transport_dA=transport_dA,
                     outflow=outflow, outflow_dh=outflow_dh, outflow_dA=outflow_dA,
                     reaction_A=reaction_A, reaction_dA=reaction_dA, reaction_dh=reaction_dh, mass=mass)


# Reference-triangle quadrature rules (points (2, nq), weights (nq,)); the area is 1/2.
CENTROID_RULE = (np.array([[1.0 / 3.0], [1.0 / 3.0]]), np.array([0.5]))
VERTEX_RULE = (np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), np.full(3, 1.0 / 6.0))
MIDPOINT_RULE = (np.array([[0.5]]), np.array([1.0]))  # reference edge [0, 1]
