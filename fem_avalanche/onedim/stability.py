"""Transverse linear stability of a travelling soliton: lambda(q), paper Eqs. (9)-(15), Fig. 2.

Perturb the 2D equations, in the frame moving with the soliton's V, about its profile
u* = (h*, A*)(x): u = u* + Re[u_hat(x) exp(lambda t + i q y)]. In that frame

    h_t = d/dx E(h, A) + (alpha/phi) d/dy (h^3 A+ h_y),   E = V (h - h0) - alpha h^3 A+ (1 - h_x/phi),
    A_t = V A_x + f(A, h, h_x) + lap A,

and the soliton is E = 0 (Eq. 7) with the steady A-equation (Eq. 8). The discretization is the
soliton's own (``steady.SolitonProblem``), so that the discrete soliton is an exact steady state:

* h: a box scheme on each cell [x_c, x_c+1], with e = E-rows / lumped mass at the nodes,
      l_c (h_c' + h_c+1')/2 = e_c+1 - e_c - (transverse term),   h held at x_max (deposit ahead).
  Where A = 0 this is upwind-free, centred transport of the static deposit with no sawtooth mode
  (the sawtooth is not in the range of the cell average), and it conserves mass up to the
  outflow behind.
* A: the model's Galerkin equation, M A_t = -G_A (G_A: the soliton's A-rows), A = 0 at x_max,
  with the lumped or consistent M of the scheme's ``mass_A``.

The rules of the reaction and of the mobility are the soliton's scheme (``Soliton.scheme``).

The y-dependence is handled by the model's own Jacobian forms (``model.weak_forms``) with the
y-derivative of trial and test functions replaced by i q: a P1 function phi(x) e^{iqy} has
grad = (phi_x, i q phi), and grad u . conj(grad v) = u_x v_x + q^2 u v, so the forms are
assembled with a real "lifted" gradient (phi_x, q phi). No form contains a y-derivative of only
one factor (the base state has h_y = 0), so the operator is real and even in q. The h-rows are
tested with cell indicators (P0), for which only the transverse part of ``transport_dh``
survives: q^2 int_cell (alpha/phi) h^3 A+ u dx.

For each q: the generalized eigenproblem lambda B u = L(q) u, solved by shift-invert Arnoldi
(``scipy.sparse.linalg.eigs`` on (L - sigma B)^-1 B), the leading eigenvalue tracked in q.
"""
from __future__ import annotations

import copy
import os
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import minimize_scalar
from skfem import CellBasis, ElementLineP0, MeshLine, asm
from skfem.element.discrete_field import DiscreteField

from ..errors import SolveError
from ..files import csv_text, json_text, write_texts
from ..progress import report, warn
from ..solver.model import weak_forms
from . import banded
from .soliton import continue_parameters, lengthened, reach
from .steady import Soliton, SolitonError, problem_for, resolve
from .steady import time_limit as steady_time_limit

LEADING_K = 4  # eigenvalues per shift-invert search for the leading one (more cost more Arnoldi work)


class StabilityError(SolveError):
    """The eigenvalue solver failed, or its answer did not pass the checks."""


def lift(basis: CellBasis, q: float) -> CellBasis:
    """A copy of a 1D basis whose functions phi(x) carry the gradient (phi_x, q phi): the
    y-derivative of phi(x) e^{iqy} with its factor i moved into the conjugated test function."""
    lifted = copy.copy(basis)
    lifted.basis = [tuple(DiscreteField(np.asarray(f), grad=np.concatenate(
        [f.grad, q * np.broadcast_to(np.asarray(f), f.grad[0].shape)[None]])) for f in phi) for phi in basis.basis]
    return lifted


def _flat_in_y(field: DiscreteField) -> DiscreteField:
    """The base state as a 2D field: gradient (u_x, 0)."""
    return DiscreteField(np.asarray(field), grad=np.concatenate([field.grad, np.zeros_like(field.grad)]))


@dataclass
class Mode:
    q: float
    lam: complex
    h: np.ndarray  # eigenvector on the line mesh (0 at x_max)
    A: np.ndarray


class TransverseStability:
    """The linearized co-moving problem about ``sol``: lambda B u = L(q) u, u = (h_hat, A_hat).

    Parameters
    ----------
    sol : Soliton
        A P1 soliton.
    """

    def __init__(self, sol: Soliton):
        if sol.weights is not None:
            raise ValueError("lambda(q) is computed on P1 lines (a box scheme); this soliton is P2 (steady.on_p2)")
        self.sol = sol
        x = sol.x
        self.N = N = len(x) - 1  # cells; nodes 0..N, node N (x_max) held
        prob = problem_for(sol)
        G, J = prob.residual_jacobian(sol.h, sol.A, sol.V, sol.h0)
        n = N + 1
        J = J[: 2 * n, : 2 * n].tocsr()
        self.steady_residual = float(np.abs(G[: 2 * n]).max())
        de = sp.diags(1.0 / prob.mass) @ J[:n]  # d e / d(h, A), e = E-rows / lumped mass
        cells = np.arange(N)
        ones = np.ones(N)
        diff = sp.csr_matrix((np.r_[-ones, ones], (np.r_[cells, cells], np.r_[cells, cells + 1])), shape=(N, n))
        ell = np.diff(x)
        avg = sp.csr_matrix((np.r_[ell, ell] / 2, (np.r_[cells, cells], np.r_[cells, cells + 1])), shape=(N, n))
        self._Lx = sp.vstack([diff @ de, -J[n:]]).tocsr()  # rows: N cells (h), n nodes (A)
        self._B = sp.block_diag([avg, prob.M_A]).tocsr()

        mesh = MeshLine(x)
        self._bm, self._bv = prob.bm, prob.bv  # the scheme's rules: the flux's and the reaction's
        self._b0 = CellBasis(mesh, ElementLineP0(), quadrature=prob.bm.quadrature)
        self._wm = {k: _flat_in_y(self._bm.interpolate(v)) for k, v in (("h", sol.h), ("A", sol.A))}
        self._wv = {k: _flat_in_y(self._bv.interpolate(v)) for k, v in (("h", sol.h), ("A", sol.A))}
        self._forms = weak_forms(sol.params)
        # unknowns: h_0..h_{N-1}, A_0..A_{N-1}; rows: the N cells, the A-rows of nodes 0..N-1
        self.keep = np.r_[0:N, n:n + N]
        self.rows = np.r_[0:N, N:2 * N]

    def transverse(self, q: float):
        """The q-dependent blocks, from the model's forms with d/dy -> i q: (T_h on cells, T_A on nodes)."""
        f = self._forms
        Th = asm(f.transport_dh, lift(self._bm, q), lift(self._b0, q), **self._wm)
        TA = (asm(f.reaction_dA, lift(self._bv, q), **self._wv)
              - asm(f.reaction_dA, lift(self._bv, 0.0), **self._wv))
        return Th, TA

    def matrices(self, q: float):
        """(L(q), B) on the free unknowns, CSC."""
        Th, TA = self.transverse(q)
        T = sp.bmat([[Th, None], [None, TA]]).tocsr()
        L = (self._Lx - T)[self.rows][:, self.keep]
        return L.tocsc(), self._B[self.rows][:, self.keep].tocsc()

    def _mode(self, q, lam, vec) -> Mode:
        N = self.N
        h, A = np.zeros(N + 1, complex), np.zeros(N + 1, complex)
        h[:N], A[:N] = vec[:N], vec[N:]
        scale = vec[np.argmax(np.abs(vec))]
        return Mode(q, complex(lam), h / scale, A / scale)

    def eigenpairs(self, q: float, sigma: float, k: int = 8) -> list[Mode]:
        """The k eigenvalues nearest the real shift sigma (shift-invert Arnoldi), by real part."""
        L, B = self.matrices(q)
        try:
            lu = banded.LineLU(L - sigma * B, self.N)
        except banded.SingularMatrix as exc:
            raise StabilityError(f"shift sigma = {sigma:g} is an eigenvalue at q = {q:g}: {exc}") from None
        op = spla.LinearOperator(L.shape, matvec=lambda v: lu.solve(B @ v), dtype=float)
        v0 = np.ones(L.shape[0])
        try:
            mu, vecs = spla.eigs(op, k=k, which="LM", v0=v0, tol=1e-12, maxiter=5000)
        except spla.ArpackNoConvergence as exc:
            raise StabilityError(f"Arnoldi did not converge at q = {q:g} (sigma = {sigma:g}): {exc}") from None
        lam = sigma + 1.0 / mu
        # Arnoldi's answer, checked: the true residual of each pair
        for i in range(len(lam)):
            r = L @ vecs[:, i] - lam[i] * (B @ vecs[:, i])
            scale = abs(L).max() * np.abs(vecs[:, i]).max()
            if np.abs(r).max() > 1e-6 * scale:
                raise StabilityError(f"eigenpair residual {np.abs(r).max():.2e} at q = {q:g}, lambda = {lam[i]:.6g}")
        order = np.argsort(-lam.real)
        return [self._mode(q, lam[i], vecs[:, i]) for i in order]

    def leading(self, q: float, estimate: float = 0.0, reach: float = 0.05) -> Mode:
        """The eigenvalue of largest real part, searched with the shift at estimate + reach and
        confirmed with a shift twice as far to the right (which would reveal anything missed).
        Each search takes the LEADING_K eigenvalues nearest its shift."""
        first = self.eigenpairs(q, estimate + reach, k=LEADING_K)[0]
        second = self.eigenpairs(q, first.lam.real + 2.0 * reach, k=LEADING_K)[0]
        if second.lam.real > first.lam.real + 1e-9 * max(1.0, abs(first.lam)):
            return self.leading(q, second.lam.real, reach)
        return first

    def dense_spectrum(self, q: float) -> np.ndarray:
        """All eigenvalues by dense QZ (for checks on small meshes), by real part."""
        L, B = self.matrices(q)
        w = sla.eig(L.toarray(), B.toarray(), right=False)
        w = w[np.isfinite(w)]
        return w[np.argsort(-w.real)]

    def dispersion(self, qs) -> list[Mode]:
        """The leading eigenvalue along qs, each search started from the previous eigenvalue.
        Progress (``report``) about every sixth of the way."""
        modes, estimate = [], 0.0
        every = max(1, len(qs) // 6)
        for i, q in enumerate(qs):
            mode = self.leading(float(q), estimate)
            modes.append(mode)
            estimate = mode.lam.real
            if (i + 1) % every == 0 or i + 1 == len(qs):
                report("stability", f"lambda(q): {i + 1}/{len(qs)} wavenumbers, lambda({q:.4g}) = {estimate:.5g}",
                       done=i + 1, total=len(qs), q=float(q), lam=float(estimate))
        return modes

    def optimum(self, qs, modes: list[Mode]) -> tuple[float, float]:
        """(q*, lambda*): the maximum of Re lambda(q), refined between the grid neighbours."""
        lam = np.array([m.lam.real for m in modes])
        k = int(np.argmax(lam))
        if k == 0 or k == len(qs) - 1:
            return float(qs[k]), float(lam[k])
        res = minimize_scalar(lambda q: -self.leading(q, lam[k]).lam.real, bounds=(qs[k - 1], qs[k + 1]),
                              method="bounded", options=dict(xatol=1e-5))
        return float(res.x), float(-res.fun)


def translation_mode(sol: Soliton) -> tuple[np.ndarray, np.ndarray]:
    """(h_x, A_x) of the soliton at the nodes (second-order differences)."""
    return np.gradient(sol.h, sol.x), np.gradient(sol.A, sol.x)


def zero_modes(T: TransverseStability, sol: Soliton) -> tuple[Mode, Mode | None, float]:
    """(translation mode, mass mode or None, |cos| of the translation mode with (h_x, A_x)) at q = 0.

    Both modes look like h_x (the mass mode shifts and reshapes the soliton), so the alignment
    alone does not tell them apart: of the eigenvalues near 0 whose modes align with h_x
    (|cos| > 0.5), translation is the one nearest 0 and the mass mode the other. The mass mode's
    eigenvalue is > 0 on the small-m branch (below the fold of h0(m)) and < 0 on the large-m one;
    near the fold, or on a coarse line, the two may pair up as complex eigenvalues."""
    hx, Ax = translation_mode(sol)
    v = np.r_[hx, Ax]

    def cos(mode):
        w = np.r_[mode.h, mode.A]
        return float(abs(np.vdot(v, w)) / (np.linalg.norm(v) * np.linalg.norm(w)))

    lead = T.leading(0.0)
    modes = T.eigenpairs(0.0, sigma=max(lead.lam.real, 0.0) + 0.01, k=8)
    aligned = sorted((m for m in modes if cos(m) > 0.5), key=lambda m: abs(m.lam))
    if not aligned:
        return lead, None, cos(lead)
    trans = aligned[0]
    rest = [m for m in aligned[1:] if not (m.lam.imag != 0 and np.isclose(m.lam, np.conj(trans.lam)))]
    mass = max(rest, key=lambda m: m.lam.real) if rest else (aligned[1] if len(aligned) > 1 else None)
    return trans, mass, cos(trans)


@dataclass
class ReducedTheory:
    """The paper's reduced model (Eqs. 11-14) from the soliton family at the soliton's m."""

    zeta1: float
    zeta2: float
    V: float
    V_m: float
    h_m: float  # d h^- / d m along the family (h^- = h0 of the steady member)

    @property
    def tau(self) -> float:
        return self.V * self.h_m

    @property
    def V_h(self) -> float:
        return self.V_m / self.h_m

    @property
    def criterion(self) -> float:
        """2 V_h zeta1 / V; > 1 means unstable (Eq. 14)."""
        return 2.0 * self.V_h * self.zeta1 / self.V

    def growth_rate(self, q):
        """Eq. (l0)."""
        q2 = np.asarray(q, float) ** 2
        z2, tau = self.zeta2, self.tau
        return 0.5 * (-q2 * (1 + z2) - tau + np.sqrt((q2 * (1 - z2) - tau) ** 2 + 4 * self.V_m * self.zeta1 * q2))

    @property
    def small_q_coefficient(self) -> float:
        """lambda ~ c q^2 as q -> 0, c = (2 V_m zeta1 / tau - 1) / 2."""
        return 0.5 * (2 * self.V_m * self.zeta1 / self.tau - 1.0)


def reduced_theory(sol: Soliton, dm: float | None = None) -> ReducedTheory:
    """zeta1 = (alpha/phi) int A h^3 h_x dx, zeta2 = (alpha/phi) int A h^3 dh/dm dx, V_m and
    dh^-/dm, from the neighbours at m -/+ dm (same mesh and phase: d/dm at the fixed phase
    condition A(0) = a_phase; zeta2 depends on that choice, zeta1 does not).

    Parameters
    ----------
    sol : Soliton
    dm : float, optional
        The step in m of the differences (default: 1e-3 m).

    Returns
    -------
    ReducedTheory
    """
    p = sol.params
    dm = dm if dm is not None else 1e-3 * sol.m
    try:
        lo, hi = (resolve(sol, mass=sol.m + s * dm) for s in (-1.0, 1.0))
    except SolitonError as exc:
        raise StabilityError(f"no neighbours of the soliton at m = {sol.m:.4g} -/+ {dm:.2g}: {exc}") from None
    x = sol.x
    mid = lambda u: 0.5 * (u[1:] + u[:-1])
    w = (p.alpha / p.phi) * np.maximum(mid(sol.A), 0.0) * mid(sol.h) ** 3 * np.diff(x)
    h_x = np.diff(sol.h) / np.diff(x)
    h_m = (hi.h - lo.h) / (2 * dm)
    return ReducedTheory(zeta1=float(w @ h_x), zeta2=float(w @ mid(h_m)), V=sol.V,
                         V_m=(hi.V - lo.V) / (2 * dm), h_m=(hi.h0 - lo.h0) / (2 * dm))


SMALL_Q = 0.002  # lambda ~ c q^2 is measured here (its agreement with the reduced theory: docs/stability.md)


@dataclass
class StabilityResult:
    """lambda(q) of one soliton and what is read off it (``analyze``).

    Attributes
    ----------
    sol : Soliton
        The soliton.
    qs : ndarray
        The wavenumbers.
    modes : list of Mode
        The leading eigenpair at each q (``lam``: the eigenvalues).
    q_star, lambda_star : float
        The most unstable wavenumber and its growth rate.
    goldstone : float
        Re lambda at q = 0 (the translation mode; 0 in exact arithmetic on an exact soliton).
    alignment : float
        |cos| between that mode and (h_x, A_x).
    small_q : float
        The numerical c in lambda ~ c q^2, at q = ``SMALL_Q``.
    reduced : ReducedTheory
        The paper's reduced model (Eqs. 11-14) at this soliton.
    mass_mode : float
        Re lambda(0) of the mass mode (> 0: the unstable small-m branch).
    """
    sol: Soliton
    qs: np.ndarray
    modes: list
    q_star: float
    lambda_star: float
    goldstone: float  # Re lambda at q = 0 (the translation mode; 0 in exact arithmetic on an exact soliton)
    alignment: float  # |cos| between that mode and (h_x, A_x)
    small_q: float  # numerical c in lambda ~ c q^2, at q = SMALL_Q
    reduced: ReducedTheory
    mass_mode: float = float("nan")  # Re lambda(0) of the mass mode (> 0: the unstable small-m branch)

    @property
    def lam(self) -> np.ndarray:
        return np.array([m.lam for m in self.modes])

    def summary(self) -> dict:
        s, p, r = self.sol, self.sol.params, self.reduced
        return dict(q_star=self.q_star, lambda_star=self.lambda_star, alpha=p.alpha, delta0=p.delta0,
                    beta=p.beta, phi=p.phi, h0=s.h0, m=s.m, V=s.V, zeta1=r.zeta1, zeta2=r.zeta2, tau=r.tau,
                    V_m=r.V_m, V_h=r.V_h, criterion=r.criterion, lambda_translation=self.goldstone,
                    lambda_mass_mode=self.mass_mode,
                    translation_alignment=self.alignment, small_q_coefficient=self.small_q,
                    small_q_coefficient_reduced=r.small_q_coefficient, soliton_residual=s.residual)

    def rows(self) -> list[dict]:
        """One row per q: the numerical lambda (real, imaginary) and the reduced theory's."""
        red = self.reduced.growth_rate(self.qs)
        return [dict(q=float(q), lambda_numeric=float(m.lam.real), lambda_numeric_imag=float(m.lam.imag),
                     lambda_reduced=float(lr)) for q, m, lr in zip(self.qs, self.modes, red)]


def analyze(sol: Soliton, qs) -> StabilityResult:
    """lambda(q) on qs, q* and lambda*, the translation mode, the small-q coefficient, and the
    reduced theory, for one soliton.

    Parameters
    ----------
    sol : Soliton
        A P1 soliton (``find_soliton``, ``reach``).
    qs : array_like
        The wavenumbers.

    Returns
    -------
    StabilityResult
    """
    T = TransverseStability(sol)
    qs = np.asarray(qs, float)
    modes = T.dispersion(qs)
    q_star, lam_star = T.optimum(qs, modes)
    g, mass, alignment = zero_modes(T, sol)
    small = T.leading(SMALL_Q, g.lam.real).lam.real / SMALL_Q**2
    return StabilityResult(sol, qs, modes, q_star, lam_star, float(g.lam.real), alignment, float(small),
                           reduced_theory(sol), float("nan") if mass is None else float(mass.lam.real))


def _zero_crossing(x, y):
    """x where y changes sign (linear interpolation of the first crossing), or None."""
    for i in range(len(x) - 1):
        if y[i] == 0:
            return float(x[i])
        if y[i] * y[i + 1] < 0:
            return float(x[i] - y[i] * (x[i + 1] - x[i]) / (y[i + 1] - y[i]))
    return None


@dataclass
class AlphaScan:
    """q*(alpha) at fixed trapped mass m: a row per alpha; alpha_c where the small-q coefficient
    changes sign (numerical) and where 2 V_h zeta1 / V = 1 (reduced theory), None if not crossed;
    ``stopped``: why the scan ended early (None: every alpha was reached).

    Attributes
    ----------
    rows : list of dict
        Per alpha: q*, lambda*, the small-q coefficient, the soliton's V and h0, the reduced theory's numbers.
    m, delta0, beta, phi : float
        The trapped mass and the parameters held fixed.
    dx, dx_front : float, float or None
        The line's spacing (and at the front).
    alpha_c, alpha_c_reduced : float or None
        Where q* vanishes: numerically, and by the reduced theory (None if not crossed).
    stopped : str or None
        Why the scan ended early.
    """
    rows: list[dict]
    m: float
    delta0: float
    beta: float
    phi: float
    dx: float
    dx_front: float | None
    alpha_c: float | None
    alpha_c_reduced: float | None
    stopped: str | None

    def record(self) -> dict:
        """scan.json: everything but the rows (scan.csv)."""
        return {k: v for k, v in self.__dict__.items() if k != "rows"}

    def save(self, out: str) -> None:
        """scan.csv and scan.json (the picture: ``viz.plots.alpha_scan``)."""
        os.makedirs(out, exist_ok=True)
        write_texts({os.path.join(out, "scan.csv"): csv_text([{k: float(v) for k, v in r.items()} for r in self.rows]),
                     os.path.join(out, "scan.json"): json_text(self.record())})  # both or neither


def scan_alpha(params, alphas, m: float, qs, dx: float = 0.25, x_min: float | None = -200.0,
               dx_front: float | None = None, scheme=None, time_limit: float | None = None) -> AlphaScan:
    """q*(alpha) and lambda*(alpha) at fixed trapped mass m (the other parameters from ``params``),
    each soliton continued from the previous alpha. alpha_c: where the small-q coefficient c of
    lambda ~ c q^2 changes sign (numerical), and where 2 V_h zeta1 / V = 1 (reduced theory).
    If continuation fails below some alpha, the scan ends there and ``stopped`` says so.
    ``scheme``: the line's rules (``SchemeSettings``; default: the lumped scheme, ``steady.LINE_SCHEME``);
    ``time_limit``: seconds the first soliton's search may take (``steady.time_limit``).

    Parameters
    ----------
    params : Parameters
        delta0, beta, phi (and the alpha to start from).
    alphas : array_like
    m : float
        The trapped mass held fixed.
    qs : array_like
        The wavenumbers.
    dx, x_min, dx_front : float
        The line.
    scheme : SchemeSettings, optional
    time_limit : float, optional

    Returns
    -------
    AlphaScan
    """


    rows, sol, stopped = [], None, None
    for alpha in sorted(alphas, reverse=True):  # continuation from large alpha (shock-like, robust) down
        target = replace(params, alpha=float(alpha))
        if sol is None:
            with steady_time_limit(time_limit):
                sol = reach(target, m=m, dx=dx, x_min=x_min, dx_front=dx_front, scheme=scheme)
        else:
            try:
                sol = continue_parameters(sol, target)
                sol = lengthened(sol) if x_min is None else sol
            except SolitonError as exc:  # the rows above this alpha stand; say where it stopped
                stopped = f"no soliton reached at alpha = {alpha:g} and below ({exc})"
                warn("scan", stopped, row=dict(alpha=float(alpha), stopped=stopped))
                break
        res = analyze(sol, qs)
        row = dict(alpha=float(alpha), h0=sol.h0, V=sol.V, q_star=res.q_star if res.lambda_star > 0 else 0.0,
                   lambda_star=max(res.lambda_star, 0.0), small_q_coefficient=res.small_q,
                   criterion=res.reduced.criterion, zeta1=res.reduced.zeta1, tau=res.reduced.tau,
                   V_m=res.reduced.V_m)
        rows.append(row)
        report("scan", f"alpha = {alpha:.4g}: q* = {row['q_star']:.4g}, lambda* = {row['lambda_star']:.3g}", row=row)
    a = np.array([r["alpha"] for r in rows])
    o = np.argsort(a)
    c = np.array([r["small_q_coefficient"] for r in rows])[o]
    crit = np.array([r["criterion"] for r in rows])[o] - 1.0
    p = params
    return AlphaScan(rows=rows, m=m, delta0=p.delta0, beta=p.beta, phi=p.phi, dx=dx, dx_front=dx_front,
                     alpha_c=_zero_crossing(a[o], c), alpha_c_reduced=_zero_crossing(a[o], crit), stopped=stopped)
