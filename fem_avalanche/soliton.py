"""Travelling solitons: steady avalanches in the frame moving with velocity V.

On a line x in [x_min, x_max] (the front near x = 0, the deposit h0 ahead), the steady problem
is the paper's Eqs. (7)-(8): the h-equation integrated once from the undisturbed deposit ahead,

    V (h - h0) = alpha h^3 A+ (1 - h_x / phi),                                   (7)
    -V A_x = f(A, h, h_x) + A_xx,     A(x_max) = 0, natural condition behind,    (8)

plus a phase condition A(0) = a_phase that fixes the translation. Given h0, the unknowns are
(h, A, V); given the trapped mass m = int (h - h0) dx, h0 is an unknown too. P1 elements;
the A-equation is the model's own weak form (``model.weak_forms``: reaction_A and its
Jacobian) plus the co-moving term; Eq. (7) is tested with the vertex rule for V (h - h0) and
the midpoint rule for the flux, the same rules the 2D transport term uses. Integrating the
h-equation once matters: the differential form in the co-moving frame is pure advection ahead
of the front (A = 0), where a Galerkin discretization decouples odd and even nodes; Eq. (7) is
algebraic there and gives h = h0 exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from skfem import BilinearForm, CellBasis, ElementLineP1, LinearForm, MeshLine, asm
from skfem.helpers import grad

from .errors import SolveError
from .model import Parameters, mobility, weak_forms

LINE_MIDPOINT = (np.array([[0.5]]), np.array([1.0]))
LINE_VERTEX = (np.array([[0.0, 1.0]]), np.array([0.5, 0.5]))


class SolitonError(SolveError):
    """No soliton: Newton failed, or the avalanche died (A -> 0) or fluidized everything."""


@dataclass
class Soliton:
    x: np.ndarray
    h: np.ndarray
    A: np.ndarray
    V: float
    h0: float
    params: Parameters
    residual: float
    newton_residuals: list

    @property
    def m(self) -> float:
        """Trapped mass int (h - h0) dx (trapezoid = the vertex rule of the P1 function)."""
        return float(np.trapezoid(self.h - self.h0, self.x))

    @property
    def h_max(self) -> float:
        return float(self.h.max())

    @property
    def h_minus(self) -> float:
        """Height far behind the front (at x_min)."""
        return float(self.h[0])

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
    """The discrete steady problem on a line mesh (nodes ``x``, front pinned at x = 0)."""

    def __init__(self, params: Parameters, x: np.ndarray, a_phase: float):
        self.params, self.x = params, np.asarray(x, float)
        if not (self.x[0] < 0.0 < self.x[-1]):
            raise ValueError("the line mesh must contain x = 0 (the front) in its interior")
        mesh = MeshLine(self.x)
        self.bm = CellBasis(mesh, ElementLineP1(), quadrature=LINE_MIDPOINT)
        self.bv = CellBasis(mesh, ElementLineP1(), quadrature=LINE_VERTEX)
        self.N = N = len(self.x)
        self.forms = weak_forms(params)
        self.flux, self.flux_dh, self.flux_dA, adv = _flux_forms(params)
        self.C = asm(adv, self.bv).tocsr()
        self.mass = np.asarray(asm(self.forms["mass"], self.bv).sum(1)).ravel()
        self.phase_node = int(np.argmin(np.abs(self.x)))
        self.a_phase = a_phase
        self.ahead = N - 1  # A = 0 held here

    def residual_jacobian(self, h, A, V, h0, jacobian=True):
        """G = (Eq. 7 rows, Eq. 8 rows, phase) and dG/d(h, A, V, h0) as a sparse matrix."""
        N, bm, bv, f = self.N, self.bm, self.bv, self.forms
        wm = dict(h=bm.interpolate(h), A=bm.interpolate(A))
        wv = dict(h=bv.interpolate(h), A=bv.interpolate(A))
        Gh = V * self.mass * (h - h0) - asm(self.flux, bm, **wm)
        GA = asm(f["reaction_A"], bv, **wv) - V * (self.C @ A)
        GA[self.ahead] = A[self.ahead]
        G = np.concatenate([Gh, GA, [A[self.phase_node] - self.a_phase]])
        if not jacobian:
            return G, None
        hh = sp.diags(V * self.mass) - asm(self.flux_dh, bm, **wm)
        hA = -asm(self.flux_dA, bm, **wm)
        Ah = asm(f["reaction_dh"], bv, **wv).tolil()
        AA = (asm(f["reaction_dA"], bv, **wv) - V * self.C).tolil()
        Ah[self.ahead, :] = 0.0
        AA[self.ahead, :] = 0.0
        AA[self.ahead, self.ahead] = 1.0
        dV = np.concatenate([self.mass * (h - h0), -(self.C @ A)])
        dV[N + self.ahead] = 0.0
        dh0 = np.concatenate([-V * self.mass, np.zeros(N)])
        phase = sp.csr_matrix(([1.0], ([0], [N + self.phase_node])), shape=(1, 2 * N))
        J = sp.bmat([[sp.bmat([[hh, hA], [Ah.tocsr(), AA.tocsr()]]), dV[:, None], dh0[:, None]],
                     [phase, None, None]], format="csr")
        return G, J

    def solve(self, h, A, V, h0, mass: float | None = None, tol=1e-10, max_iter=30) -> Soliton:
        """Newton on (h, A, V) for given h0, or on (h, A, V, h0) for given trapped mass.

        Converged when ||G|| <= tol (G is O(1): rows are integrals over cells of size dx), or
        when a full Newton step changes z by at most 1e-9 max|z| (|dz| <= 1e-9 max|z|: the
        residual has reached its floor)."""
        N = self.N
        z = np.concatenate([h, A, [V, h0]])
        residuals = []
        for it in range(max_iter):
            G, J = self._system(z, mass)
            residuals.append(float(np.linalg.norm(G)))
            if not np.isfinite(residuals[-1]):
                raise SolitonError(f"Newton diverged (residuals {residuals})")
            if residuals[-1] <= tol:
                sol = Soliton(self.x, z[:N], z[N:2 * N], float(z[-2]), float(z[-1]), self.params,
                              residuals[-1], residuals)
                return self._check(sol)
            d = spla.spsolve(J.tocsc(), -G)
            step = 1.0
            while True:  # damping: keep h > 0 and V > 0, and make the residual decrease
                trial = z.copy()
                trial[: len(d)] += step * d
                if trial[:N].min() > 0 and trial[-2] > 0:
                    Gt, _ = self._system(trial, mass, jacobian=False)
                    if np.linalg.norm(Gt) < residuals[-1]:
                        break
                step *= 0.5
                if step < 1.0 / 64.0:
                    raise SolitonError(f"Newton stalled: no decrease of the residual along the step"
                                       f" (residuals {residuals[-5:]})")
            z = trial
            if step == 1.0 and np.abs(d).max() <= 1e-9 * np.abs(z).max():
                G, _ = self._system(z, mass, jacobian=False)
                residuals.append(float(np.linalg.norm(G)))
                return self._check(Soliton(self.x, z[:N], z[N:2 * N], float(z[-2]), float(z[-1]),
                                           self.params, residuals[-1], residuals))
        raise SolitonError(f"Newton did not converge in {max_iter} iterations (residuals {residuals[-5:]})")

    def _system(self, z, mass, jacobian=True):
        N = self.N
        G, J = self.residual_jacobian(z[:N], z[N:2 * N], z[-2], z[-1], jacobian)
        if mass is None:
            return G, (J[:, :-1] if jacobian else None)
        G = np.concatenate([G, [float(self.mass @ (z[:N] - z[-1])) - mass]])
        if not jacobian:
            return G, None
        row = np.concatenate([self.mass, np.zeros(N + 1), [-self.mass.sum()]])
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
    prob = SolitonProblem(params or sol.params, sol.x, sol.A[np.argmin(np.abs(sol.x))])
    return prob.solve(h, A, V, sol.h0 if h0 is None else h0, mass=mass)


def relax(params: Parameters, h0: float, dx: float = 0.5, x_min: float = -120.0, x_max: float = 30.0,
          t_relax: float = 60.0, width: float = 20.0, window: float = 2.0, tau: float = 10.0,
          start: Soliton | None = None, upwind: bool = True, log: list | None = None):
    """A first guess by relaxation in the co-moving frame.

    The model's time-dependent equations plus the frame term, u_t = V u_x + (V dx/2) u_xx -
    (model operator), upwinded because this is a first guess only (the steady problem is solved
    without it), on a quasi-1D strip (the 2D solver, one cell across) from x_min (free outflow
    behind) to x_max (h = h0 and A = 0 held ahead), started from a fluidized stripe just behind
    x = 0 or from the soliton ``start``. Every ``window`` time units the frame velocity is
    corrected by the front's drift and pulled back to x = 0 over ``tau``:
    V <- V + dx_f/dt + x_f/tau, with x_f where A falls to half its maximum ahead of the crest.

    Returns (x, h, A, V); ``log`` collects (t, x_f, V, m, h behind) per window. Raises
    SolitonError when the avalanche dies, when it leaves the layer behind fluidized (A reaches
    the rear end), or when the front runs out of the domain."""
    from .assembly import P1System
    from .mesh import rectangle
    from .settings import Initial, SolverOptions, TimeOptions
    from .timestep import BDF2, TimeStepError

    dom = rectangle(x_max - x_min, dx, dx, left="outflow", right="inflow")
    S = P1System(dom, params)
    stepper = BDF2(S, TimeOptions(t_end=t_relax, rtol=1e-2, atol=1e-2, dt_max=1.0), SolverOptions(linear="direct"),
                   u_dirichlet=(h0, 0.0))
    row = np.flatnonzero(np.abs(dom.dof_coords[1]) < 1e-9)
    row = row[np.argsort(dom.dof_coords[0][row])]
    x = dom.dof_coords[0][row] + x_min
    if start is None:
        u0 = Initial(h0=h0, width=width, x_center=-x_min - 0.5 * width)(dom)
    else:
        xd = dom.dof_coords[0] + x_min
        u0 = np.concatenate([np.interp(xd, start.x, start.h, left=start.h[0], right=h0),
                             np.interp(xd, start.x, start.A, left=0.0, right=0.0)])
        S.frame_velocity = start.V
        S.frame_diffusion = 0.5 * start.V * dx if upwind else 0.0
    state = stepper.initial_state(u0)

    def front(A):
        k = int(np.argmax(A))
        ahead = np.flatnonzero(A[k:] < 0.5 * A[k])
        if not len(ahead):
            return x[-1]
        j = k + ahead[0]  # A[j-1] >= A_max/2 > A[j]: interpolate the crossing
        return x[j - 1] + (A[j - 1] - 0.5 * A[k]) / (A[j - 1] - A[j]) * (x[j] - x[j - 1])

    xf = front(state.u[S.n:][row])
    while state.t < t_relax - 1e-9:
        try:
            state = stepper.advance(state, min(t_relax, state.t + window))
        except TimeStepError as exc:
            raise SolitonError(f"relaxation failed at t = {state.t:.4g} (h0 = {h0:g}): {exc}") from None
        h, A = state.u[: S.n][row], state.u[S.n:][row]
        if A.max() < 1e-3:
            raise SolitonError(f"no soliton: the avalanche died (max A = {A.max():.2g} at t = {state.t:.4g},"
                               f" h0 = {h0:g})")
        if A[x < x_min + 0.1 * (x_max - x_min)].max() > 0.05 * A.max():
            raise SolitonError(f"no localized soliton: the layer behind the front stays fluidized (A reaches"
                               f" the rear end x = {x_min:g} by t = {state.t:.4g}, h0 = {h0:g})")
        x_new = front(A)
        if x_new > x_max - 10.0 or x_new < x_min + 0.4 * (x_max - x_min):
            raise SolitonError(f"relaxation lost the front (x_f = {x_new:.4g} at t = {state.t:.4g}, h0 = {h0:g})")
        S.frame_velocity += (x_new - xf) / window + x_new / tau
        S.frame_diffusion = 0.5 * abs(S.frame_velocity) * dx if upwind else 0.0
        if log is not None:
            log.append((state.t, x_new, S.frame_velocity, float(np.trapezoid(h - h0, x)), float(h[0])))
        xf = x_new
    if S.frame_velocity <= 0:
        raise SolitonError(f"relaxation ended with frame velocity {S.frame_velocity:.3g} <= 0 (h0 = {h0:g})")
    return x - xf, h, A, S.frame_velocity


def find_soliton(params: Parameters, h0: float, dx: float = 0.25, x_min: float = -120.0,
                 x_max: float = 30.0, guess=None, t_relax: float = 20.0, mass: float | None = None,
                 dx_front: float | None = None) -> Soliton:
    """The soliton on deposit h0: relax in the co-moving frame (or take ``guess`` = (x, h, A, V)),
    then Newton on the steady problem.

    The relaxation is short (``t_relax``): long enough for the stripe to take a soliton's shape,
    not for the slow selection of the trapped mass (relaxation time ~10^3), so the relaxed
    profile is still transient (h behind != h0). Newton at fixed h0 often stalls from it; with
    the trapped mass prescribed and h0 free it converges (on both branches of h0(m)), and
    continuation in h0 then brings that soliton to the requested h0. The member found is the
    one connected to the stripe's mass (40): at h0 = 2.285 the small-m member (m = 29), below
    the fold of h0(m). The large-m member of the same h0, the one a long run selects, is reached
    by ``soliton_with_mass``.

    Newton starts on the guess's spacing (the relaxation's is 0.5) and the mesh is halved down
    to ``dx``, each level starting from the one before (a fine mesh is out of Newton's reach
    from a coarse profile); a given guess is solved at fixed h0 directly, or at the trapped mass
    ``mass`` (h0 free, starting from h0) if that is given (more robust near a fold).
    ``dx_front``: finer spacing in the band around the front (``line_mesh``), reached by halving."""
    relaxed = guess is None
    if relaxed:
        guess = relax(params, h0, dx=0.5, x_min=x_min, x_max=x_max, t_relax=t_relax)
    levels = [dx]
    coarse = float(np.median(np.diff(guess[0])))
    while levels[0] < coarse - 1e-12:
        levels.insert(0, min(coarse, 2.0 * levels[0]))
    fronts = [None] * len(levels)
    if dx_front is not None and dx_front < dx:  # then refine the front band, halving its spacing
        f = dx
        while f > dx_front * (1 + 1e-12):
            f = max(dx_front, 0.5 * f)
            levels.append(dx)
            fronts.append(f)
    sol = None
    for level, front in zip(levels, fronts):
        xg, hg, Ag, Vg = guess if sol is None else (sol.x, sol.h, sol.A, sol.V)
        x = line_mesh(x_min, x_max, level, front)
        h = np.interp(x, xg, hg, left=hg[0], right=h0)
        A = np.interp(x, xg, Ag, left=0.0, right=0.0)
        a_phase = 0.5 * float(np.max(Ag)) if sol is None else sol.A[np.argmin(np.abs(sol.x))]
        A[np.argmin(np.abs(x))] = a_phase
        problem = SolitonProblem(params, x, a_phase)
        if sol is None and relaxed:
            sol = continue_h0(problem.solve(h, A, Vg, h0, mass=float(np.trapezoid(h - h0, x))), h0)
        else:
            sol = problem.solve(h, A, Vg, h0 if sol is None else sol.h0, mass=mass)
    return sol


FRONT_BAND = (-10.0, 5.0)


def line_mesh(x_min: float, x_max: float, dx: float, dx_front: float | None = None,
              band=FRONT_BAND, growth: float = 1.1) -> np.ndarray:
    """Nodes on [x_min, x_max] with a node at x = 0: spacing dx, or dx_front inside ``band``
    around the front, growing from there by at most ``growth`` per cell up to dx."""
    if dx_front is None or dx_front >= dx:
        x = np.linspace(x_min, x_max, int(round((x_max - x_min) / dx)) + 1)
        return x - x[np.argmin(np.abs(x))]
    sides = []
    for end, edge in ((x_max, band[1]), (-x_min, -band[0])):
        pts, step, pos = [0.0], dx_front, 0.0
        while pos < end - 1e-9:
            step = dx_front if pos < edge else min(dx, step * growth)
            pos = min(pos + step, end) if end - pos - step > 0.3 * step else end
            pts.append(pos)
        sides.append(np.array(pts))
    right, left = sides
    return np.concatenate([-left[:0:-1], right])


def continue_h0(sol: Soliton, h0: float) -> Soliton:
    """The soliton on deposit h0 connected to ``sol`` by continuation in h0 (see ``family``)."""
    if abs(sol.h0 - h0) <= 1e-12 * h0:
        return sol
    fam = family(sol, [h0])
    hit = [s for s in fam if abs(s.h0 - h0) <= 1e-12 * h0]
    if not hit:
        reach = min(fam, key=lambda s: abs(s.h0 - h0))
        raise SolitonError(f"no soliton on h0 = {h0:g} connected to the one at h0 = {sol.h0:.4g} (m = {sol.m:.4g}):"
                           f" continuation in h0 stopped at h0 = {reach.h0:.4g} (a fold of h0(m), or the end"
                           " of the family)")
    return hit[0]


def family(start: Soliton, h0_values, max_halvings: int = 6) -> list[Soliton]:
    """Natural-parameter continuation in h0 from ``start``, outward on each side: a secant
    predictor from the last two members, Newton, and the step halved when Newton fails. A side
    ends where no soliton is found any more (e.g. past a fold of h0(m)); the members found are
    returned sorted by h0."""
    found = [start]
    values = np.asarray(sorted(h0_values), float)
    for side in (values[values > start.h0], values[values < start.h0][::-1]):
        path = [start]
        for target in side:
            step, ok = target - path[-1].h0, True
            while ok and abs(target - path[-1].h0) > 1e-12:
                prev = path[-1]
                step = np.sign(target - prev.h0) * min(abs(step), abs(target - prev.h0))
                for _ in range(max_halvings + 1):
                    h, A, V = prev.h, prev.A, prev.V
                    if len(path) > 1:  # secant predictor in h0
                        q = path[-2]
                        w = step / (prev.h0 - q.h0)
                        h, A, V = h + w * (h - q.h), A + w * (A - q.A), V + w * (V - q.V)
                    try:
                        path.append(resolve(prev, h0=prev.h0 + step, guess=(np.maximum(h, 1e-6), A, V)))
                        break
                    except SolitonError:
                        step *= 0.5
                else:
                    ok = False
            if not ok:
                break
            found.append(path[-1])
    return sorted(found, key=lambda s: s.h0)


def soliton_with_mass(params: Parameters, m: float, h0_guess: float = 2.285, dx: float = 0.25,
                      x_min: float = -120.0, max_halvings: int = 6, start: Soliton | None = None) -> Soliton:
    """The soliton of trapped mass m: find the one on h0_guess (or take ``start``), then
    continue in m with h0 free (Newton on (h, A, V, h0)), halving the mass step when Newton
    fails. m is the good parameter: this passes the fold of h0(m) where continuation in h0
    stops."""
    if not m > 0:
        raise ValueError(f"the trapped mass m must be > 0, got {m}")
    sol = start if start is not None else find_soliton(params, h0_guess, dx=dx, x_min=x_min)
    step = 0.1 * (m - sol.m)
    while abs(m - sol.m) > 1e-9 * m:
        step = np.sign(m - sol.m) * min(abs(step), abs(m - sol.m))
        for _ in range(max_halvings + 1):
            try:
                sol = resolve(sol, params, mass=sol.m + step)
                step *= 1.5
                break
            except SolitonError:
                step *= 0.5
        else:
            raise SolitonError(f"no soliton of mass {m:g} reached from m = {sol.m:.4g} (h0 = {sol.h0:.4g}):"
                               " past a fold of the family, or no soliton of that mass exists")
    return sol


def velocity_slope(fam: list[Soliton]) -> np.ndarray:
    """V_m = dV/dm along a family (second-order differences in m; the members sorted by m)."""
    m = np.array([s.m for s in fam])
    V = np.array([s.V for s in fam])
    if len(fam) < 2:
        return np.full(len(fam), np.nan)
    o = np.argsort(m)
    out = np.empty(len(fam))
    out[o] = np.gradient(V[o], m[o])
    return out


def plot_family(fam: list[Soliton], path: str, members: int = 3) -> None:
    """Profiles h(x) and A(x) of a few members and, inset, V against m (like the paper's Fig. 1)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_h, ax_A) = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    pick = np.unique(np.linspace(0, len(fam) - 1, min(members, len(fam))).round().astype(int))
    for i, style in zip(pick, ("-", "--", "-.", ":")):
        s = fam[i]
        label = f"m = {s.m:.1f}, V = {s.V:.2f}"
        ax_h.plot(s.x, s.h, style, label=label)
        ax_A.plot(s.x, s.A, style, label=label)
    ax_h.set_ylabel("h")
    ax_A.set_ylabel("A")
    ax_A.set_xlabel("x - x_front")
    ax_h.legend(loc="lower left", fontsize=8)
    inset = ax_h.inset_axes([0.1, 0.42, 0.3, 0.5])
    m = [s.m for s in fam]
    inset.plot(m, [s.V for s in fam], "o-", ms=3)
    inset.set_xlabel("m", fontsize=8)
    inset.set_ylabel("V", fontsize=8)
    inset.tick_params(labelsize=7)
    p = fam[0].params
    fig.suptitle(f"alpha = {p.alpha:g}, delta0 = {p.delta0:g}, beta = {p.beta:g}, phi = {p.phi:g}", fontsize=9)
    fig.tight_layout()
    from .output import atomic_write
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)


def continue_parameters(sol: Soliton, target: Parameters, max_halvings: int = 12) -> Soliton:
    """Homotopy in (alpha, phi, delta0, beta) from ``sol.params`` to ``target`` at the fixed
    trapped mass of ``sol`` (h0 free): the route to parameter sets where no first guess is at
    hand. The step grows by 1.5 after a success and halves after a failure."""
    p0, m = sol.params, sol.m
    names = ("alpha", "phi", "delta0", "beta")
    s, ds = 0.0, 0.1
    halvings = 0
    while s < 1.0 - 1e-12:
        ds = min(ds, 1.0 - s)
        q = Parameters(**{k: (1 - s - ds) * getattr(p0, k) + (s + ds) * getattr(target, k) for k in names})
        try:
            sol = resolve(sol, q, mass=m)
            s, ds, halvings = s + ds, 1.5 * ds, 0
        except SolitonError:
            ds, halvings = 0.5 * ds, halvings + 1
            if halvings > max_halvings:
                raise SolitonError(f"parameter continuation stalled at {s:.3f} of the way from {p0} to {target}"
                                   f" (m = {m:.4g})") from None
    return sol


def reach(params: Parameters, h0: float | None = None, m: float | None = None, dx: float = 0.25,
          x_min: float = -120.0, dx_front: float | None = None) -> Soliton:
    """The soliton at ``params`` on deposit h0, or of trapped mass m, by the first route that
    works: directly (relaxation at these parameters); else from the Fig. 3-parameter soliton
    continued in m (to m, or 60 past the fold), then in the parameters at fixed m
    (``continue_parameters``), then in h0 if h0 is asked for. Routes run at dx = 0.5; the
    result is then refined to ``dx`` (and ``dx_front`` at the front) by mesh sequencing."""
    if (h0 is None) == (m is None):
        raise ValueError("give exactly one of h0 and m")
    coarse = max(dx, 0.5)
    errors = []
    try:
        sol = (find_soliton(params, h0, dx=coarse, x_min=x_min) if m is None else
               soliton_with_mass(params, m, h0_guess=2.285, dx=coarse, x_min=x_min))
    except SolitonError as exc:
        errors.append(f"directly: {exc}")
        try:
            sol = soliton_with_mass(Parameters(), m if m is not None else 60.0, dx=coarse, x_min=x_min)
            sol = continue_parameters(sol, params)
            sol = continue_h0(sol, h0) if m is None else sol
        except SolitonError as exc2:
            errors.append(f"via the Fig. 3 parameters: {exc2}")
            raise SolitonError("no soliton reached. " + " | ".join(errors)) from None
    if dx < coarse or dx_front is not None:
        sol = find_soliton(params, sol.h0, dx=dx, x_min=x_min, guess=(sol.x, sol.h, sol.A, sol.V), mass=m,
                           dx_front=dx_front)
    return sol
