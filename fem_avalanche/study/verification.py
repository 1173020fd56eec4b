"""Verification: manufactured solutions and observed orders of convergence.

Manufactured solution on the square [0, L]^2 (x downhill), for t in [0, T]::

    h* = H0 + tilt (x - L/2) + 0.3 cos(kx) cos(ky) cos t + 0.15 cos(2kx) sin t
    A* = 0.8 + 0.25 cos(kx) cos t + 0.15 cos(ky) sin t + 0.1 cos(kx) cos(ky),   k = 2 pi / L

Its sources, derived symbolically (sympy) from the strong form in ``model.py``,

    s_h = h*_t + div F(h*, A*),   F = alpha h^3 A (e_x - grad h / phi)
    s_A = A*_t - f(A*, h*, h*_x) - lap A*

enter the discrete system like the mass, lumped: ``M du/dt + F(u) = M s(t)``. Everything is
active: the mobility h^3 A (A* > 0.3), the slope correction beta h_x in delta, the c2 A^2 and
A^3 terms. Periodic meshes take tilt = 0. The walled mesh (four walls, no flux) takes tilt = phi:
the derivatives of every cosine vanish on the walls, so F . n = 0 and grad A . n = 0 there and
the natural boundary conditions of the discrete problem hold for h*, A* exactly.

Studies (``fem-avalanche convergence``):
  space  the MMS on a sequence of meshes, dt proportional to the mesh size; L2 and H1-seminorm
         errors of h and A at t = T and the observed orders (P1: 2 and 1).
  time   the MMS on one mesh with fixed steps (BDF2, no adaptivity); the error against a run
         with 8x smaller steps on the same mesh isolates the time error (order 2). The error
         against h*, A* is reported too: it stalls at the spatial error of that mesh.
  self   no exact solution: the soliton speed V on refined line meshes, and the centroid of A
         after a short 2D run on refined meshes; successive differences give the observed
         order and a Richardson-extrapolated value.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.interpolate import CubicSpline
from skfem import CellBasis, ElementTriP1

from ..config.settings import SchemeSettings, SolverOptions, TimeOptions
from ..constants import H0, LINE_X_MIN
from ..errors import SolveError
from ..extras import require
from ..meshing import domain as mesh_mod
from ..onedim import soliton
from ..progress import report
from ..solver.assembly import P1System
from ..solver.model import Parameters
from ..solver.timestep import BDF2

MMS_MESHES = ("structured", "unstructured", "walled")  # the meshes of a convergence study


class VerificationError(SolveError):
    pass


# --- the manufactured solution ----------------------------------------------------------------

@dataclass
class Manufactured:
    """h*, A*, their gradients and the sources s_h, s_A, as numpy functions f(x, y, t)."""

    params: Parameters
    L: float
    tilt: float
    H0: float
    h: Callable = field(repr=False)
    A: Callable = field(repr=False)
    h_x: Callable = field(repr=False)
    h_y: Callable = field(repr=False)
    A_x: Callable = field(repr=False)
    A_y: Callable = field(repr=False)
    s_h: Callable = field(repr=False)
    s_A: Callable = field(repr=False)


def manufactured(params: Parameters, L: float = 8.0, walled: bool = False, H0: float | None = None) -> Manufactured:
    """Build h*, A* and derive s_h, s_A with sympy (see the module docstring)."""
    sy = require("sympy")

    x, y, t = sy.symbols("x y t", real=True)
    k = 2 * sy.pi / L
    tilt = params.phi if walled else 0.0
    H0 = (3.0 if walled else 2.5) if H0 is None else H0
    h = H0 + tilt * (x - L / 2) + 0.3 * sy.cos(k * x) * sy.cos(k * y) * sy.cos(t) + 0.15 * sy.cos(2 * k * x) * sy.sin(t)
    A = 0.8 + 0.25 * sy.cos(k * x) * sy.cos(t) + 0.15 * sy.cos(k * y) * sy.sin(t) + 0.1 * sy.cos(k * x) * sy.cos(k * y)
    a, phi, beta, d0 = params.alpha, params.phi, params.beta, params.delta0
    hx, hy = sy.diff(h, x), sy.diff(h, y)
    Fx = a * h**3 * A * (1 - hx / phi)
    Fy = -a * h**3 * A * hy / phi
    delta = d0 + beta * hx
    lam0 = delta - 1 - sy.pi**2 / (4 * h**2)
    c2 = 8 * (2 - delta) / (3 * sy.pi)
    f = lam0 * A + c2 * A**2 - sy.Rational(3, 4) * A**3
    exprs = dict(h=h, A=A, h_x=hx, h_y=hy, A_x=sy.diff(A, x), A_y=sy.diff(A, y),
                 s_h=sy.diff(h, t) + sy.diff(Fx, x) + sy.diff(Fy, y),
                 s_A=sy.diff(A, t) - f - sy.diff(A, x, 2) - sy.diff(A, y, 2))
    fn = {}
    for name, e in exprs.items():
        g = sy.lambdify((x, y, t), e, "numpy")
        # constants lambdify to scalars; broadcast so every function returns an array of x's shape
        fn[name] = (lambda g: lambda X, Y, T: np.broadcast_to(g(X, Y, T), np.shape(X)).astype(float))(g)
    return Manufactured(params=params, L=L, tilt=tilt, H0=H0, **fn)


def strong_residuals(ms: Manufactured, x, y, t, eps: float = 1e-3):
    """h_t + div F - s_h and A_t - f - lap A - s_A for h*, A*, by central differences (O(eps^2)).

    Independent of the symbolic derivation: only h* and A* themselves are evaluated.
    """
    p = ms.params
    H, A = ms.h, ms.A

    def d(fun, i, X, Y, T):  # central difference in x (i=0), y (1) or t (2)
        e = [0.0, 0.0, 0.0]
        e[i] = eps
        return (fun(X + e[0], Y + e[1], T + e[2]) - fun(X - e[0], Y - e[1], T - e[2])) / (2 * eps)

    def flux(i):
        def F(X, Y, T):
            g = p.alpha * H(X, Y, T) ** 3 * A(X, Y, T)
            return g * ((1.0 if i == 0 else 0.0) - d(H, i, X, Y, T) / p.phi)
        return F

    r_h = d(H, 2, x, y, t) + d(flux(0), 0, x, y, t) + d(flux(1), 1, x, y, t) - ms.s_h(x, y, t)
    hx = d(H, 0, x, y, t)
    delta = p.delta0 + p.beta * hx
    h, a = H(x, y, t), A(x, y, t)
    f = (delta - 1 - math.pi**2 / (4 * h**2)) * a + 8 * (2 - delta) / (3 * math.pi) * a**2 - 0.75 * a**3
    lap = sum((A(x + e0, y + e1, t) - 2 * a + A(x - e0, y - e1, t)) / eps**2 for e0, e1 in ((eps, 0), (0, eps)))
    r_A = d(A, 2, x, y, t) - f - lap - ms.s_A(x, y, t)
    return r_h, r_A


# --- solving the MMS and measuring errors -------------------------------------------------------

def mms_domain(kind: str, L: float, n: int, base: int = 8) -> mesh_mod.Domain:
    """Size L / n: n cells per side (structured; walled: four walls), or a gmsh mesh of size
    L / base refined uniformly (unstructured; n / base must be a power of 2), so that the
    unstructured family is nested and of one quality."""
    if kind == "structured":
        return mesh_mod.rectangle(L, L, L / n)
    if kind == "unstructured":
        times = round(math.log2(n / base)) if n >= base else -1
        if times < 0 or base * 2**times != n:
            raise VerificationError(f"unstructured levels must be {base} times a power of 2, got {n}")
        return mesh_mod.refined(mesh_mod.gmsh_rectangle(L, L, L / base), times)
    if kind == "walled":
        return mesh_mod.rectangle(L, L, L / n, left="wall", right="wall", bottom="wall", top="wall")
    raise VerificationError(f"mesh kind must be one of {', '.join(MMS_MESHES)}, got {kind!r}")


@dataclass
class FixedStepRun:
    u: np.ndarray
    steps: int
    newton: int
    residual: float  # largest final Newton residual over the steps
    seconds: float


def fixed_step_run(S: P1System, u0: np.ndarray, T: float, steps: int, source=None) -> FixedStepRun:
    """BDF2 with ``steps`` equal steps from u0 at t = 0 to t = T (no adaptivity, direct or AMG),
    with the masses of S's scheme."""
    dt = T / steps
    stepper = BDF2(S, TimeOptions.fixed(dt, T),
                   SolverOptions(newton_tol=1e-9, newton_max_iter=20, clip_negative_A=source is None), source=source)
    state = stepper.initial_state(u0)
    stats = dict(newton=0, residual=0.0)

    def on_step(_, rep):
        stats["newton"] += rep.newton_iterations
        stats["residual"] = max(stats["residual"], rep.residuals[-1])

    start = time.perf_counter()
    state = stepper.advance(state, T, on_step)
    if state.steps != steps:
        raise VerificationError(f"expected {steps} steps of {dt:g}, took {state.steps}")
    return FixedStepRun(state.u, state.steps, int(stats["newton"]), stats["residual"], time.perf_counter() - start)


def solve_mms(ms: Manufactured, dom: mesh_mod.Domain, T: float, steps: int,
              scheme: SchemeSettings | None = None) -> FixedStepRun:
    """The MMS from the exact initial state to t = T, with the load M s(t) (M: the scheme's mass
    matrix of each equation, lumped or consistent)."""
    scheme = scheme or SchemeSettings()
    S = P1System(dom, ms.params, scheme)
    xd, yd = dom.dof_coords

    def times_mass(kind, v):
        return S.consistent_mass @ v if kind == "consistent" else S.mass * v

    load = lambda t: np.concatenate([times_mass(scheme.mass_h, ms.s_h(xd, yd, t)),
                                     times_mass(scheme.mass_A, ms.s_A(xd, yd, t))])
    return fixed_step_run(S, np.concatenate([ms.h(xd, yd, 0.0), ms.A(xd, yd, 0.0)]), T, steps, load)


def errors(dom: mesh_mod.Domain, u: np.ndarray, ms: Manufactured | None, t: float,
           ref: np.ndarray | None = None) -> dict:
    """L2 norm and H1 seminorm of u_h - u (u = h*, A* at t, or the P1 field ``ref``), 4th-order quadrature."""

    basis = CellBasis(dom.mesh, ElementTriP1(), intorder=4)
    x, y = np.asarray(basis.global_coordinates())
    n, out = dom.ndof, {}
    for i, name in enumerate(("h", "A")):
        uh = basis.interpolate(u[i * n:(i + 1) * n][dom.dof])
        if ref is None:
            val = getattr(ms, name)(x, y, t)
            gx, gy = getattr(ms, name + "_x")(x, y, t), getattr(ms, name + "_y")(x, y, t)
        else:
            r = basis.interpolate(ref[i * n:(i + 1) * n][dom.dof])
            val, (gx, gy) = np.asarray(r), r.grad
        out[f"L2_{name}"] = float(np.sqrt(np.sum((np.asarray(uh) - val) ** 2 * basis.dx)))
        out[f"H1_{name}"] = float(np.sqrt(np.sum(((uh.grad[0] - gx) ** 2 + (uh.grad[1] - gy) ** 2) * basis.dx)))
    return out


def observed_orders(sizes, errs) -> list[float]:
    """p_k = log(e_{k-1} / e_k) / log(s_{k-1} / s_k); NaN for the first entry."""
    s, e = np.asarray(sizes, float), np.asarray(errs, float)
    return [float("nan")] + list(np.log(e[:-1] / e[1:]) / np.log(s[:-1] / s[1:]))


# --- studies --------------------------------------------------------------------------------------

@dataclass
class Study:
    """A convergence table: rows of measured values, the theoretical orders, and a plot recipe.

    Attributes
    ----------
    name : str
        The study (its table's title).
    columns : list of str
        The table's columns.
    rows : list of dict
        A row per level: its size and the measured errors or values, with observed orders.
    expected : dict
        The theoretical order of each column that has one.
    x : str
        The column plotted along x.
    notes : list of str
        What the table's reader should know (a warning, a fit).
    size_label : str
        What the sizes of a study without an exact solution are.
    """

    name: str
    columns: list
    rows: list = field(default_factory=list)
    expected: dict = field(default_factory=dict)  # error column -> theoretical order
    x: str = "size"  # abscissa of the log-log plot
    notes: list = field(default_factory=list)
    size_label: str = "mesh size"  # the plot's x axis where no exact solution gives errors

    def finest_orders(self) -> dict:
        return {c: self.rows[-1][f"p_{c}"] for c in self.expected}

    def add_orders(self):
        for c in self.expected:
            p = observed_orders([r[self.x] for r in self.rows], [r[c] for r in self.rows])
            for r, pk in zip(self.rows, p):
                r[f"p_{c}"] = pk
        self.columns = self.columns + [f"p_{c}" for c in self.expected]

    def table(self) -> str:
        wide = ("quantity", "value", "richardson")  # values are read to many digits; quantities are names
        width = {c: 16 if c in wide else 11 for c in self.columns}
        head = " ".join(f"{c:>{width[c]}}" for c in self.columns)

        def fmt(c, v):
            if isinstance(v, (int, np.integer)):
                return f"{v:>{width[c]}d}"
            return f"{v:>{width[c]}}" if isinstance(v, str) else f"{v:>{width[c]}.{10 if c in wide else 4}g}"
        lines = [self.name, head] + [" ".join(fmt(c, r[c]) for c in self.columns) for r in self.rows]
        if self.expected:
            lines.append("finest pair: " + ", ".join(f"{c} order {p:.3f} (theory {self.expected[c]})"
                                                     for c, p in self.finest_orders().items()))
        return "\n".join(lines + self.notes)



def _level(row: dict) -> None:
    """A study's level is done: one progress event with its row."""
    keep = ("quantity", "size", "dt", "dofs", "L2_h", "L2_A", "value", "seconds")
    report("level", "  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                     for k, v in row.items() if k in keep), row=row)

def space_study(kind: str = "structured", levels=(8, 16, 32, 64), params: Parameters | None = None,
                L: float = 8.0, T: float = 0.5, courant: float = 0.25, scheme: SchemeSettings | None = None) -> Study:
    """MMS errors at t = T on meshes of size L / n for n in ``levels``, dt = courant * size
    (rounded so that T / dt is an integer: dt then halves exactly with the size)."""
    params = params or Parameters()
    ms = manufactured(params, L, walled=kind == "walled")
    st = Study(f"space convergence, {kind} mesh (MMS, P1, BDF2 with dt = {courant:g} h, T = {T:g})",
               ["size", "dofs", "dt", "L2_h", "H1_h", "L2_A", "H1_A", "newton", "residual", "seconds"],
               expected=dict(L2_h=2, H1_h=1, L2_A=2, H1_A=1))
    for n in levels:
        dom = mms_domain(kind, L, n)
        steps = max(2, round(T * n / (courant * L)))
        run = solve_mms(ms, dom, T, steps, scheme)
        st.rows.append(dict(size=L / n, dofs=dom.ndof, dt=T / steps, **errors(dom, run.u, ms, T),
                            newton=run.newton, residual=run.residual, seconds=run.seconds))
        _level(st.rows[-1])
    st.add_orders()
    return st


def time_study(steps=(4, 8, 16, 32), n: int = 32, kind: str = "structured", params: Parameters | None = None,
               L: float = 8.0, T: float = 1.0, ref_factor: int = 8, scheme: SchemeSettings | None = None) -> Study:
    """MMS with fixed steps T / k on one mesh; errors against the run with ref_factor x more steps."""
    params = params or Parameters()
    ms = manufactured(params, L, walled=kind == "walled")
    dom = mms_domain(kind, L, n)
    ref = solve_mms(ms, dom, T, steps[-1] * ref_factor, scheme)
    st = Study(f"time convergence, {kind} mesh {n}x{n} (MMS, BDF2, fixed steps, T = {T:g};"
               f" reference: {steps[-1] * ref_factor} steps on the same mesh)",
               ["dt", "steps", "L2_h", "L2_A", "H1_h", "H1_A", "exact_L2_h", "exact_L2_A", "newton", "residual",
                "seconds"],
               expected=dict(L2_h=2, L2_A=2, H1_h=2, H1_A=2), x="dt")
    for k in steps:
        run = solve_mms(ms, dom, T, k, scheme)
        ex = errors(dom, run.u, ms, T)
        st.rows.append(dict(dt=T / k, steps=k, **errors(dom, run.u, None, T, ref=ref.u),
                            exact_L2_h=ex["L2_h"], exact_L2_A=ex["L2_A"],
                            newton=run.newton, residual=run.residual, seconds=run.seconds))
        _level(st.rows[-1])
    st.add_orders()
    exact = errors(dom, ref.u, ms, T)
    st.notes.append(f"spatial error of this mesh (reference run against h*, A*): L2_h {exact['L2_h']:.3g},"
                    f" L2_A {exact['L2_A']:.3g}")
    return st


def richardson(sizes, values) -> tuple[float, float]:
    """Observed order from the last three values and the extrapolated limit."""
    (s1, s2, s3), (v1, v2, v3) = sizes[-3:], values[-3:]
    r = s2 / s3
    if not math.isclose(s1 / s2, r, rel_tol=1e-6):
        raise VerificationError(f"Richardson needs a constant refinement ratio, got sizes {sizes[-3:]}")
    d1, d2 = v2 - v1, v3 - v2
    if d1 == 0 or d2 == 0 or d1 * d2 < 0:
        return float("nan"), float("nan")  # not monotone: no asymptotic order to extrapolate with
    p = math.log(d1 / d2) / math.log(r)
    if p <= 0:
        return p, float("nan")  # the differences grow: nothing to extrapolate to
    return p, v3 + d2 / (r**p - 1)


def self_rows(quantity: str, sizes, values, extra) -> list[dict]:
    rows = []
    for k, (s, v) in enumerate(zip(sizes, values)):
        diff = v - values[k - 1] if k else float("nan")
        p, ext = richardson(sizes[: k + 1], values[: k + 1]) if k >= 2 else (float("nan"), float("nan"))
        rows.append(dict(quantity=quantity, size=s, value=v, diff=diff, order=p, richardson=ext, **extra[k]))
    return rows


def soliton_speed(sizes=(0.5, 0.25, 0.125), params: Parameters | None = None, h0: float = H0) -> list[dict]:
    """V of the travelling soliton (deposit h0) on line meshes of spacing ``sizes``."""

    params = params or Parameters()
    values, extra = [], []
    for dx in sizes:
        start = time.perf_counter()
        s = soliton.reach(params, h0=h0, dx=dx, x_min=LINE_X_MIN)
        values.append(s.V)
        extra.append(dict(dofs=len(s.x), newton=len(s.newton_residuals) - 1, residual=s.residual,
                          seconds=time.perf_counter() - start))
        _level(dict(quantity="soliton V", size=dx, value=s.V))
    return self_rows("soliton V", list(sizes), values, extra)


def run_centroid(sizes=(0.5, 0.25, 0.125), params: Parameters | None = None, T: float = 5.0,
                 courant: float = 0.25, Ly: float = 8.0, bend: float = 2.0) -> list[dict]:
    """Centroid X_A = int x A / int A at t = T of a 2D run on a periodic 160 x Ly strip, fixed
    steps dt = courant * size. The start is smooth and the same function on every mesh: the
    soliton on the deposit h0 = 2.285 (line mesh dx = 0.125, cubic spline), its front at x = 130
    bent by ``bend`` cos(2 pi y / Ly), its tail blended into the deposit over 0 < x < 10."""


    params = params or Parameters()
    sol = soliton.reach(params, h0=H0, dx=0.125, x_min=LINE_X_MIN)
    h_s, A_s = CubicSpline(sol.x, sol.h), CubicSpline(sol.x, sol.A)
    Lx = 160.0
    values, extra = [], []
    for dx in sizes:
        dom = mesh_mod.rectangle(Lx, Ly, dx)
        S = P1System(dom, params)
        x, y = dom.dof_coords
        xi = np.clip(x - 130.0 - bend * np.cos(2 * np.pi * y / Ly), sol.x[0], sol.x[-1])
        w = 0.5 * (1 - np.cos(np.pi * np.clip(x / 10.0, 0, 1)))  # periodic seam: tail -> deposit
        h = np.where(x < 10.0, sol.h0 + (sol.h_minus - sol.h0) * w, h_s(xi))
        run = fixed_step_run(S, np.concatenate([h, np.maximum(A_s(xi), 0.0)]), T, max(2, round(T / (courant * dx))))
        A = run.u[S.n:]
        values.append(float(S.mass @ (x * A) / (S.mass @ A)))
        extra.append(dict(dofs=dom.ndof, newton=run.newton, residual=run.residual, seconds=run.seconds))
        _level(dict(quantity="2D run X_A", size=dx, value=values[-1]))
    return self_rows(f"2D run X_A(t={T:g})", list(sizes), values, extra)


def self_study(soliton_sizes=(0.5, 0.25, 0.125), run_sizes=(0.5, 0.25, 0.125), params=None) -> Study:
    rows = []
    if soliton_sizes:
        rows += soliton_speed(soliton_sizes, params)
    if run_sizes:
        rows += run_centroid(run_sizes, params)
    st = Study("self-convergence (successive refinements, no exact solution)",
               ["quantity", "size", "dofs", "value", "diff", "order", "richardson", "newton", "seconds"], rows)
    return st
