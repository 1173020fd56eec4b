"""Travelling solitons: steady avalanches in the frame moving with velocity V.

On a line x in [x_min, x_max] (the front near x = 0, the deposit h0 ahead), the steady problem
is the paper's Eqs. (7)-(8): the h-equation integrated once from the undisturbed deposit ahead,

    V (h - h0) = alpha h^3 A+ (1 - h_x / phi),                                   (7)
    -V A_x = f(A, h, h_x) + A_xx,     A(x_max) = 0, natural condition behind,    (8)

plus a phase condition A(0) = a_phase that fixes the translation. Given h0, the unknowns are
(h, A, V); given the trapped mass m = int (h - h0) dx, h0 is an unknown too. P1 elements (P2 as
a reference: ``on_p2``);
the A-equation is the model's own weak form (``model.weak_forms``: reaction_A and its
Jacobian) plus the co-moving term; Eq. (7) is tested with the 2D scheme's rules
(``SchemeSettings``): V (h - h0) with the lumped or the consistent mass (``mass_h``), the
reaction at the vertices or by 3-point Gauss (``reaction``), the flux's mobility at the midpoint
or by the same Gauss rule (``mobility``). The default is the lumped scheme (``LINE_SCHEME``): the
line tools refine until converged, and at dx = 0.5 the consistent h-mass degrades lambda(q)
(docs/accuracy.md). Integrating the
h-equation once matters: the differential form in the co-moving frame is pure advection ahead
of the front (A = 0), where a Galerkin discretization decouples odd and even nodes; Eq. (7) is
algebraic there and gives h = h0 exactly.
"""
from __future__ import annotations

import contextlib
import contextvars
import time
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.integrate import trapezoid
from skfem import BilinearForm, CellBasis, ElementLineP1, ElementLineP2, LinearForm, MeshLine, asm
from skfem.helpers import grad

from ..config.settings import SchemeSettings
from ..errors import SolveError
from ..solver.model import Parameters, mobility, weak_forms
from . import banded

LINE_MIDPOINT = (np.array([[0.5]]), np.array([1.0]))
LINE_VERTEX = (np.array([[0.0, 1.0]]), np.array([0.5, 0.5]))


def line_gauss(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre of this many points on the reference [0, 1]: exact to degree 2 points - 1."""
    g, w = np.polynomial.legendre.leggauss(points)
    return 0.5 * (g[None, :] + 1.0), 0.5 * w


LINE_GAUSS = line_gauss(3)  # exact to degree 5: the consistent mass
LINE_GAUSS5 = line_gauss(5)  # degree 9: P2's reaction (A^3 v is of degree 8)


LINE_SCHEME = SchemeSettings.lumped()  # the line tools' default rules
_LIMIT: contextvars.ContextVar[tuple[float, float] | None] = contextvars.ContextVar("soliton_time_limit", default=None)
# (deadline, seconds) or None


@contextlib.contextmanager
def time_limit(seconds: float | None):
    """Within this block every Newton solve of a soliton raises SolitonError once ``seconds`` of
    wall time have passed (None: no limit): a search where no soliton exists ends."""
    token = _LIMIT.set(None if seconds is None else (time.monotonic() + seconds, seconds))
    try:
        yield
    finally:
        _LIMIT.reset(token)


def line_rules(scheme: SchemeSettings) -> tuple:
    """(reaction rule, mobility rule) on the line for the 2D scheme's choices: "gauss" of degree d
    is the line's Gauss-Legendre rule of d/2 + 1 points (exact to degree d + 1)."""
    gauss = line_gauss(scheme.gauss_degree // 2 + 1)
    return (gauss if scheme.reaction == "gauss" else LINE_VERTEX,
            gauss if scheme.mobility == "gauss" else LINE_MIDPOINT)


class SolitonError(SolveError):
    """No soliton: Newton failed, or the avalanche died (A -> 0) or fluidized everything.
    ``last``: the last soliton a continuation reached before it failed, if any."""

    def __init__(self, message: str, last=None):
        super().__init__(message)
        self.last = last


class TimeLimitError(SolveError):
    """The soliton search ran out of its time (``time_limit``): not a SolitonError, so that no route
    catches it and tries another."""


@dataclass
class Soliton:
    """A travelling soliton of Eqs. (7)-(8) on a line: h(x - V t), A(x - V t).

    Attributes
    ----------
    x, h, A : ndarray
        The line's nodes and the profile on them, in the co-moving frame (the front near x = 0).
    V : float
        The speed downhill.
    h0 : float
        The deposit ahead.
    params : Parameters
        The model's parameters.
    residual : float
        The steady residual's norm at the solution.
    newton_residuals : list of float
        Newton's residuals, one per iteration.
    scheme : SchemeSettings
        The line's rules (default the lumped scheme, ``LINE_SCHEME``).
    weights : ndarray or None
        P2 lines: int phi_i dx of each dof (None: P1, the trapezoid rule).
    """
    x: np.ndarray
    h: np.ndarray
    A: np.ndarray
    V: float
    h0: float
    params: Parameters
    residual: float
    newton_residuals: list
    scheme: SchemeSettings = LINE_SCHEME
    weights: np.ndarray | None = None  # P2: int phi_i dx of each dof (else the trapezoid rule)

    @property
    def m(self) -> float:
        """Trapped mass int (h - h0) dx (trapezoid = the vertex rule of the P1 function)."""
        if self.weights is not None:
            return float(self.weights @ (self.h - self.h0))
        return float(trapezoid(self.h - self.h0, self.x))

    @property
    def h_max(self) -> float:
        return float(self.h.max())

    @property
    def h_minus(self) -> float:
        """Height far behind the front (at x_min)."""
        return float(self.h[0])

    def summary(self) -> dict:
        """The soliton's numbers and parameters (soliton.json)."""
        p = self.params
        return dict(V=self.V, m=self.m, h0=self.h0, h_max=self.h_max, h_minus=self.h_minus,
                    front_width=self.front_width, alpha=p.alpha, delta0=p.delta0, beta=p.beta, phi=p.phi,
                    residual=self.residual, newton_residuals=list(self.newton_residuals))

    def profile_rows(self) -> list[dict]:
        return [dict(x=x, h=h, A=a) for x, h, a in zip(self.x.tolist(), self.h.tolist(), self.A.tolist())]

    @property
    def front_width(self) -> float:
        """Distance over which h - h0 falls from 90% to 10% of h_max - h0 ahead of the crest."""
        k = int(np.argmax(self.h))
        x, d = self.x[k:], (self.h[k:] - self.h0) / (self.h_max - self.h0)
        return float(np.interp(0.1, d[::-1], x[::-1]) - np.interp(0.9, d[::-1], x[::-1]))


def _flux_forms(p: Parameters):
    """The flux of Eq. (7), alpha g (1 - h_x/phi), g = h^3 A+, and its derivatives."""

    @LinearForm
    def flux(v, w):
        g, _, _ = mobility(w.h, w.A)
        return p.alpha * g * (1.0 - grad(w.h)[0] / p.phi) * v

    @BilinearForm
    def flux_dh(u, v, w):
        g, g_h, _ = mobility(w.h, w.A)
        return p.alpha * (g_h * u * (1.0 - grad(w.h)[0] / p.phi) - g * grad(u)[0] / p.phi) * v

    @BilinearForm
    def flux_dA(u, v, w):
        _, _, g_A = mobility(w.h, w.A)
        return p.alpha * g_A * u * (1.0 - grad(w.h)[0] / p.phi) * v

    @BilinearForm
    def advection(u, v, w):
        return grad(u)[0] * v

    return flux, flux_dh, flux_dA, advection


class SolitonProblem:
    """The discrete steady problem on a line mesh (nodes ``x``, front pinned at x = 0), with the
    rules of ``scheme`` (``bm``: the flux's basis, ``bv``: the reaction's).

    ``degree = 2``: P2 elements, a reference through ``skfem.asm`` (the 2D solver is P1). ``x``
    then lists every dof in order, the elements' vertices x[::2] and their midpoints x[1::2];
    the masses are consistent and every term is integrated by the 5-point Gauss rule."""

    def __init__(self, params: Parameters, x: np.ndarray, a_phase: float, scheme: SchemeSettings | None = None,
                 degree: int = 1):
        self.params, self.x = params, np.asarray(x, float)
        self.scheme = scheme = scheme or LINE_SCHEME
        if not (self.x[0] < 0.0 < self.x[-1]):
            raise ValueError("the line mesh must contain x = 0 (the front) in its interior")
        self.degree, self._perm = degree, None
        if degree == 1:
            mesh, element = MeshLine(self.x), ElementLineP1()
            reaction_rule, mobility_rule = line_rules(scheme)
            exact, gauss = LINE_VERTEX, LINE_GAUSS  # the vertex rule is exact for grad(u) v
        elif degree == 2:
            if len(self.x) % 2 == 0 or not np.allclose(self.x[1::2], 0.5 * (self.x[:-1:2] + self.x[2::2])):
                raise ValueError("P2: x must be the vertices x[::2] with their midpoints x[1::2] between")
            if replace(scheme, gauss_degree=SchemeSettings().gauss_degree) != SchemeSettings():
                raise ValueError("P2 is offered with the default rules only (consistent masses, Gauss)")
            mesh, element = MeshLine(np.ascontiguousarray(self.x[::2])), ElementLineP2()
            reaction_rule = mobility_rule = exact = gauss = LINE_GAUSS5
            # skfem numbers the vertices first, then one midpoint per element: where each lands in x
            nv = mesh.p.shape[1]
            self._perm = np.r_[2 * np.arange(nv), 2 * np.arange(nv - 1) + 1]
            self._order = np.argsort(self._perm)
        else:
            raise ValueError(f"degree must be 1 or 2, got {degree!r}")
        self.bm = CellBasis(mesh, element, quadrature=mobility_rule)
        self.bv = CellBasis(mesh, element, quadrature=reaction_rule)
        self.N = N = len(self.x)
        self.forms = weak_forms(params)
        self.flux, self.flux_dh, self.flux_dA, adv = _flux_forms(params)
        exact = CellBasis(mesh, element, quadrature=exact)
        self.C = self._asm(adv, exact).tocsr()
        self.mass = np.asarray(self._asm(self.forms.mass, exact).sum(1)).ravel()  # lumped
        consistent = self._asm(self.forms.mass, CellBasis(mesh, element, quadrature=gauss)).tocsr()
        self.M_h = consistent if scheme.mass_h == "consistent" else sp.diags(self.mass).tocsr()
        self.M_A = consistent if scheme.mass_A == "consistent" else sp.diags(self.mass).tocsr()
        self.phase_node = int(np.argmin(np.abs(self.x)))
        self.a_phase = a_phase
        self.ahead = N - 1  # A = 0 held here

    def _asm(self, form, basis, **w):
        """skfem's asm, in the order of x (P2: skfem's own order permuted)."""
        K = asm(form, basis, **w)
        if self._perm is None:
            return K
        return K[self._order] if K.ndim == 1 else K.tocsr()[self._order][:, self._order]

    def _fields(self, basis, h, A):
        if self._perm is not None:
            h, A = h[self._perm], A[self._perm]
        return dict(h=basis.interpolate(h), A=basis.interpolate(A))

    def residual_jacobian(self, h, A, V, h0, jacobian=True):
        """G = (Eq. 7 rows, Eq. 8 rows, phase) and dG/d(h, A, V, h0) as a sparse matrix."""
        N, bm, bv, f, asm_ = self.N, self.bm, self.bv, self.forms, self._asm
        wm, wv = self._fields(bm, h, A), self._fields(bv, h, A)
        Gh = V * (self.M_h @ (h - h0)) - asm_(self.flux, bm, **wm)
        GA = asm_(f.reaction_A, bv, **wv) - V * (self.C @ A)
        GA[self.ahead] = A[self.ahead]
        G = np.concatenate([Gh, GA, [A[self.phase_node] - self.a_phase]])
        if not jacobian:
            return G, None
        hh = V * self.M_h - asm_(self.flux_dh, bm, **wm)
        hA = -asm_(self.flux_dA, bm, **wm)
        Ah = asm_(f.reaction_dh, bv, **wv).tolil()
        AA = (asm_(f.reaction_dA, bv, **wv) - V * self.C).tolil()
        Ah[self.ahead, :] = 0.0
        AA[self.ahead, :] = 0.0
        AA[self.ahead, self.ahead] = 1.0
        dV = np.concatenate([self.M_h @ (h - h0), -(self.C @ A)])
        dV[N + self.ahead] = 0.0
        dh0 = np.concatenate([-V * self.mass, np.zeros(N)])
        phase = sp.csr_matrix(([1.0], ([0], [N + self.phase_node])), shape=(1, 2 * N))
        J = sp.bmat([[sp.bmat([[hh, hA], [Ah.tocsr(), AA.tocsr()]]), dV[:, None], dh0[:, None]],
                     [phase, None, None]], format="csr")
        return G, J

    def solve(self, h, A, V, h0, mass: float | None = None, tol=1e-10, max_iter=30,
              constraint=None) -> Soliton:
        """Newton on (h, A, V) for given h0, or on (h, A, V, h0) for given trapped mass, or for
        one linear condition ``constraint`` = (row, value): row . (h, A, V, h0) = value (the
        pseudo-arclength condition of ``arclength``).

        Converged when ||G|| <= tol (G is O(1): rows are integrals over cells of size dx), or
        when a full Newton step changes z by at most 1e-9 max|z| (|dz| <= 1e-9 max|z|: the
        residual has reached its floor)."""
        N = self.N
        z = np.concatenate([h, A, [V, h0]])
        residuals = []
        limit = _LIMIT.get()
        for _ in range(max_iter):
            if limit is not None and time.monotonic() > limit[0]:
                raise TimeLimitError(f"no soliton reached within the time limit of {limit[1]:g} s (there may be none"
                                   " at these parameters; the limit: time_limit, or --time-limit)")
            G, J = self.system(z, mass, constraint=constraint)
            residuals.append(float(np.linalg.norm(G)))
            if not np.isfinite(residuals[-1]):
                raise SolitonError(f"Newton diverged (residuals {residuals})")
            if residuals[-1] <= tol:
                sol = Soliton(self.x, z[:N], z[N:2 * N], float(z[-2]), float(z[-1]), self.params,
                              residuals[-1], residuals, self.scheme, self._weights())
                return self._check(sol)
            d = banded.solve(J, -G, N)
            step = 1.0
            while True:  # damping: keep h > 0 and V > 0, and make the residual decrease
                trial = z.copy()
                trial[: len(d)] += step * d
                if trial[:N].min() > 0 and trial[-2] > 0:
                    Gt, _ = self.system(trial, mass, jacobian=False, constraint=constraint)
                    if np.linalg.norm(Gt) < residuals[-1]:
                        break
                step *= 0.5
                if step < 1.0 / 64.0:
                    raise SolitonError(f"Newton stalled: no decrease of the residual along the step"
                                       f" (residuals {residuals[-5:]})")
            z = trial
            if step == 1.0 and np.abs(d).max() <= 1e-9 * np.abs(z).max():
                G, _ = self.system(z, mass, jacobian=False, constraint=constraint)
                residuals.append(float(np.linalg.norm(G)))
                return self._check(Soliton(self.x, z[:N], z[N:2 * N], float(z[-2]), float(z[-1]),
                                           self.params, residuals[-1], residuals, self.scheme, self._weights()))
        raise SolitonError(f"Newton did not converge in {max_iter} iterations (residuals {residuals[-5:]})")

    def _weights(self) -> np.ndarray | None:
        return None if self.degree == 1 else self.mass

    def mass_row(self) -> np.ndarray:
        """m = row . (h, A, V, h0): the trapped mass is linear in the unknowns."""
        return np.concatenate([self.mass, np.zeros(self.N + 1), [-self.mass.sum()]])

    def system(self, z, mass, jacobian=True, constraint=None):
        """The bordered Newton system (G, dG/dz) at z = (h, A, V, h0): the steady equations, and
        the row that fixes the mass (``mass``) or h0 (None), or ``constraint``'s row."""
        N = self.N
        G, J = self.residual_jacobian(z[:N], z[N:2 * N], z[-2], z[-1], jacobian)
        if mass is not None:
            if constraint is not None:
                raise ValueError("give the mass or a constraint, not both")
            constraint = (self.mass_row(), mass)
        if constraint is None:
            return G, (J[:, :-1] if jacobian else None)
        row, value = constraint
        G = np.concatenate([G, [float(row @ z) - value]])
        if not jacobian:
            return G, None
        return G, sp.vstack([J, sp.csr_matrix(row[None, :])]).tocsr()

    def _check(self, sol: Soliton) -> Soliton:
        if sol.A.max() < 1e-3:
            raise SolitonError("no soliton: the avalanche died (A -> 0 everywhere)")
        if sol.A[0] > 1e-3 * sol.A.max():
            raise SolitonError(f"no localized soliton: A = {sol.A[0]:.3g} at the rear end x = {sol.x[0]:g}"
                               " (the layer stays fluidized; enlarge the domain behind, or the whole layer flows)")
        return sol


def resolve(sol: Soliton, params: Parameters | None = None, h0: float | None = None,
            mass: float | None = None, guess=None) -> Soliton:
    """Newton from a neighbouring soliton ``sol`` (same mesh and phase) for changed parameters,
    h0 or prescribed mass; ``guess`` = (h, A, V) overrides sol's profile as the start."""
    h, A, V = guess if guess is not None else (sol.h, sol.A, sol.V)
    prob = problem_for(sol, params=params)
    return prob.solve(h, A, V, sol.h0 if h0 is None else h0, mass=mass)


def problem_for(sol: Soliton, x: np.ndarray | None = None, params: Parameters | None = None,
                a_phase: float | None = None) -> SolitonProblem:
    """The steady problem of ``sol``'s scheme, on its mesh and phase unless given others."""
    if a_phase is None:
        a_phase = float(sol.A[np.argmin(np.abs(sol.x))])
    return SolitonProblem(params or sol.params, sol.x if x is None else x, a_phase, sol.scheme,
                          degree=1 if sol.weights is None else 2)


def p2_nodes(x_min: float, x_max: float, dx: float) -> np.ndarray:
    """The dofs of P2 elements of size dx on [x_min, x_max] with a vertex at x = 0: the vertices
    and, between each two, the midpoint."""
    v = np.linspace(x_min, x_max, int(round((x_max - x_min) / dx)) + 1)
    v = v - v[np.argmin(np.abs(v))]
    return np.ravel(np.c_[v[:-1], 0.5 * (v[:-1] + v[1:])]).tolist() + [v[-1]]


def on_p2(sol: Soliton, dx: float, mass: float | None = None) -> Soliton:
    """The soliton of ``sol``'s deposit h0 (or of trapped mass ``mass``) and phase on P2
    elements of size dx over sol's line, by Newton from sol's profile: the P2 reference of the
    line tools' P1 (docs/accuracy.md)."""
    x = np.array(p2_nodes(sol.x[0], sol.x[-1], dx))
    a_phase = float(np.interp(0.0, sol.x, sol.A))
    prob = SolitonProblem(sol.params, x, a_phase, SchemeSettings(), degree=2)
    return prob.solve(np.interp(x, sol.x, sol.h), np.interp(x, sol.x, sol.A), sol.V, sol.h0, mass=mass)
