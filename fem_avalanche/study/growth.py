"""The growth rate of a transverse modulation of a soliton, measured with the 2D solver: an
independent check of the linear theory lambda(q) of ``stability.py``.

The soliton is extruded in y on a strip [x_min, x_max] x [0, 2 pi / q] (periodic in y, so it
holds exactly one wavelength), its front shifted by s cos(q y), and the 2D solver (its own
Galerkin operator, BDF2, Newton) runs it in the lab frame: deposit h = h0, A = 0 held at the
inflow x_max, free outflow at x_min. A moving window keeps the soliton in the strip: whenever
the front has advanced an even number k of cells, every stored state is shifted back by k
columns of nodes and fresh deposit enters at x_max. On the checkerboard mesh
(``mesh.rectangle(diagonals="checker")``, symmetric under y -> -y) a shift by an even number of
cells is a symmetry of the discretization, so the window changes nothing but the bookkeeping.

The measured quantity is the cos(q y) Fourier coefficient of the front position x0(y) (the
A-centroid of each row of nodes, ``analysis.FrontTracker``); the rate is the slope of its log.

Why not the co-moving frame, where the soliton is steady and dt could be large: there the
static deposit becomes pure advection u_t = V u_x, which central (Galerkin) differences carry
undamped and with reversed group velocity for short waves; at the front tip these sawtooth
waves grew and swamped the mode. In the lab frame the deposit does not move and has no waves.

The time step: the front crosses |V| dt / dx cells a step, and BDF2's time error in the rate
grows with it (measured: docs/accuracy.md). ``dt=None`` takes the largest step of at most
``CELLS_PER_STEP`` cells (and 0.1) that divides the sampling interval; a longer one is warned of.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..config.settings import AdaptSettings, SchemeSettings, SolverOptions, TimeOptions
from ..errors import SolveError
from ..meshing.adapt import Adapter
from ..meshing.domain import rectangle
from ..onedim.stability import TransverseStability
from ..onedim.steady import Soliton
from ..progress import report, warn
from ..runner.adaptive import AdaptiveMesh, Discretization
from ..runner.analysis import FrontTracker, fit_slope
from ..runner.loop import Observer, TimeLoop, output_times
from ..runner.sampling import sampling_matrix
from ..solver.assembly import P1System
from ..solver.timestep import BDF2

CELLS_PER_STEP = 0.25  # |V| dt / dx: the front's cells a step (the rate's time error it gives: docs/accuracy.md)


class GrowthError(SolveError):
    pass


def step_for(V: float, dx: float, every: float) -> float:
    """The fixed step of ``measure(dt=None)``: the largest one that divides ``every`` with
    |V| dt <= CELLS_PER_STEP dx and dt <= 0.1."""
    dt_max = min(0.1, CELLS_PER_STEP * dx / max(abs(V), 1e-12))
    return every / np.ceil(every / dt_max - 1e-9)


def _warn_if_long(V: float, dt: float, dx: float) -> None:
    cells = abs(V) * dt / dx
    if cells > CELLS_PER_STEP * (1 + 1e-9):
        warn("growth", f"growth rate: the front moves {cells:.2f} cells a step (|V| dt / dx, dt = {dt:g},"
             f" dx = {dx:g}); its time error can reach 1% at 0.5 cells a step and 0.25% at"
             f" {CELLS_PER_STEP:g} (docs/accuracy.md): take dt <= {CELLS_PER_STEP * dx / abs(V):.3g}, or dt=None",
             cells_per_step=cells)


@dataclass
class GrowthMeasurement:
    """A growth rate measured with the 2D solver (``measure``, ``measure_adaptive``).

    Attributes
    ----------
    q : float
    rate : float
        The fitted d log |x0_hat(q)| / dt.
    rate_early, rate_late : float
        The same fit on the first and the second half of the fit window.
    times, amplitudes : ndarray
        The samples of |x0_hat(q)|.
    sin_ratio : float
        Largest |sin(q y) part| / |cos(q y) part| (0 on the y-symmetric mesh).
    V : float
        The mean front speed.
    nodes : int
    dx, dy : float
    steps, newton_iterations : int
    seconds : float
    """
    q: float
    rate: float  # fitted d log |x0_hat(q)| / dt
    rate_early: float  # the same fit on the first and second half of the fit window,
    rate_late: float   # to show the growth has become exponential
    times: np.ndarray
    amplitudes: np.ndarray
    sin_ratio: float  # largest |sin(q y) part| / |cos(q y) part|: 0 on the y-symmetric mesh
    V: float  # mean front speed over the run
    nodes: int
    dx: float
    dy: float
    steps: int
    newton_iterations: int
    seconds: float

    @property
    def exponential(self) -> bool:
        """Whether the two halves of the fit window agree within 5%: one exponential, no transient."""
        return abs(self.rate_early - self.rate_late) < 0.05 * abs(self.rate)


def _initial(sol: Soliton, q: float, start: str, shift: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The extruded soliton, perturbed at wavenumber q ("shift" of the front, or the "mode")."""
    if start == "shift":
        xs = x - shift * np.cos(q * y)
        return np.concatenate([np.interp(xs, sol.x, sol.h), np.interp(xs, sol.x, sol.A)])
    if start == "mode":
        e = TransverseStability(sol).leading(q)
        eh, eA = e.h, e.A
        rot = np.conj(eA[np.argmax(np.abs(eA))]) / np.abs(eA).max()
        scale = shift * np.abs(np.gradient(sol.A, sol.x)).max()
        eh, eA = (scale * (v * rot).real for v in (eh, eA))
        c = np.cos(q * y)
        return np.concatenate([np.interp(x, sol.x, sol.h) + c * np.interp(x, sol.x, eh),
                               np.maximum(np.interp(x, sol.x, sol.A) + c * np.interp(x, sol.x, eA), 0.0)])
    raise GrowthError(f"start must be 'shift' or 'mode', got {start!r}")


def _rates(t: np.ndarray, a: np.ndarray, t_from: float) -> dict:
    """The log-slope of the amplitude a(t) over t >= t_from, and over the two halves of that window."""
    fit = t >= t_from
    if fit.sum() < 4:
        raise GrowthError(f"only {fit.sum()} samples in the fit window; lower 'every' or fit_from")
    mid = np.flatnonzero(fit)[fit.sum() // 2]
    idx = np.arange(len(t))

    def slope(sel):
        return fit_slope(t[sel], a[sel], log=True, t_from=-np.inf)

    return dict(rate=slope(fit), rate_early=slope(fit & (idx <= mid)), rate_late=slope(fit & (idx >= mid)))


class MovingWindow:
    """Shift a state on the structured strip back by k columns of nodes: node (i, j) takes the
    value of node (i + k, j), and the columns freed at x_max take the deposit u_D. For even k
    this is a symmetry of the checkerboard discretization (tested)."""

    def __init__(self, dom, dx: float, dy: float, u_D: np.ndarray):
        x, y = dom.dof_coords
        self.i, self.j = np.rint(x / dx).astype(int), np.rint(y / dy).astype(int)
        self.nx, self.u_D, self.n = int(self.i.max()), u_D, dom.ndof
        self.node = np.full((self.nx + 1, self.j.max() + 1), -1)
        self.node[self.i, self.j] = np.arange(self.n)

    def shift(self, u: np.ndarray, k: int) -> np.ndarray:
        if k % 2:
            raise GrowthError(f"the window moves by an even number of cells, got {k}")
        n, out = self.n, self.u_D.copy()
        ok = self.i + k <= self.nx
        src = self.node[self.i[ok] + k, self.j[ok]]
        out[:n][ok], out[n:][ok] = u[:n][src], u[n:][src]
        return out


def measure(sol: Soliton, q: float, dx: float = 0.5, dy: float | None = None,
            x_min: float | None = None, x_max: float | None = None, shift: float = 0.05,
            start: str = "shift", t_end: float = 60.0, fit_from: float = 0.4, every: float = 2.0,
            dt: float | None = None, half: bool = False, solver: str = "auto",
            diagonals: str = "checker", scheme: SchemeSettings | None = None) -> GrowthMeasurement:
    """Run the extruded soliton with a cos(q y) perturbation to t_end with fixed BDF2 steps dt
    (the error controller would follow the front across every node) and fit the growth rate of
    the cos(q y) part of x0(y) over t >= fit_from t_end.

    ``start``: "shift" moves the front by ``shift`` cos(q y); it excites every mode of
    wavenumber q, and the slower decaying ones take t ~ 50 to fade. "mode" adds the leading
    eigenvector of ``stability.TransverseStability`` instead (scaled to a front displacement of
    about ``shift``), so the exponential sets in at once; the rate is still the 2D solver's.

    ``half``: run on [0, pi/q] with walls (no flux) at y = 0 and pi/q instead. Both are mirror
    lines of the y-periodic checkerboard mesh (ny even), so the walled half-strip holds the
    cos(q y) mode exactly, at half the cost (tested); the sin part is then not measured.

    ``diagonals``: "checker" (default) or "parallel", the cut of the cells
    (``mesh.rectangle``); the parallel mesh has no mirror lines, so not with ``half``.
    ``scheme``: the 2D scheme's rules (``SchemeSettings``; default: the default scheme).
    ``dt``: the fixed step; None takes ``step_for(sol.V, dx, every)`` (module docstring), and a
    step on which the front crosses more than ``CELLS_PER_STEP`` cells is warned of.

    Parameters
    ----------
    sol : Soliton
        The soliton extruded along y.
    q : float
        The wavenumber.
    dx, dy : float
        The mesh (dy default dx).
    x_min, x_max : float, optional
        The strip in the co-moving frame (default the soliton's line).
    shift : float
        The initial perturbation's size.
    start : str
        "shift" or "mode".
    t_end, fit_from, every : float
        The run's end, where the fit starts (a fraction of t_end), the sampling interval.
    dt : float, optional
    half : bool
    solver : str
        The linear solver.
    diagonals : str
    scheme : SchemeSettings, optional

    Returns
    -------
    GrowthMeasurement
    """
    scheme = scheme or SchemeSettings()
    for name, val in (("q", q), ("dx", dx), ("every", every), ("t_end", t_end)):
        if not val > 0:
            raise GrowthError(f"{name} must be > 0, got {val}")
    dt = step_for(sol.V, dx, every) if dt is None else dt
    if not dt > 0:
        raise GrowthError(f"dt must be > 0, got {dt}")
    scheme.warn_if_coarse(dx)
    _warn_if_long(sol.V, dt, dx)
    if half and diagonals != "checker":
        raise GrowthError(f"the walled half-strip needs the checkerboard mesh, got diagonals={diagonals!r}")
    x_min = float(sol.x[0]) if x_min is None else x_min
    x_max = float(sol.x[-1]) if x_max is None else x_max
    dom, nx, ny, dy = _strip(q, dx, dy, x_max - x_min, half, diagonals)
    S = P1System(dom, sol.params, scheme)
    n = S.n
    x, y = dom.dof_coords[0] + x_min, dom.dof_coords[1]
    u0 = _initial(sol, q, start, shift, x, y)
    u_D = np.concatenate([np.full(n, sol.h0), np.zeros(n)])
    stepper = BDF2(S, TimeOptions.fixed(dt, t_end), SolverOptions(linear=solver),
                   u_dirichlet=u_D)

    window = MovingWindow(dom, dx, dy, u_D)
    rows = np.arange(ny // 2 + 1 if half else ny) * dy
    tracker = FrontTracker(dom, S.mass, strips=len(rows))
    proj = _projection(q, rows, ny, half)
    state = stepper.initial_state(u0)
    samples = _WindowSamples(tracker, window, proj, dx, nx, float(np.mean(tracker.positions(u0[n:]))))
    t0 = time.perf_counter()
    state = TimeLoop(Discretization(dom, S, stepper), [samples]).run(state, output_times(every, t_end, start=1))
    t, c = np.array(samples.times), np.array(samples.coef)
    a = np.abs(c)
    V = float((np.mean(samples.x0) + samples.offset - samples.home) / t_end)
    return GrowthMeasurement(q=q, **_rates(t, a, fit_from * t_end), times=t, amplitudes=a,
                             sin_ratio=float(np.max(np.abs(c.imag) / a)), V=V, nodes=n, dx=dx,
                             dy=dy, steps=state.steps, newton_iterations=samples.newton,
                             seconds=time.perf_counter() - t0)


class _WindowSamples(Observer):
    """At every sample time: x0(y) (the A-centroid per strip), its mode coefficient ``proj @ x0``,
    and the window moved back by whole checkerboard cells (``MovingWindow``) when the front has
    gone two cells or more downhill (``offset``: the distance moved so far)."""

    def __init__(self, tracker, window, proj, dx, nx, home):
        self.tracker, self.window, self.proj, self.dx, self.nx, self.home = tracker, window, proj, dx, nx, home
        self.times, self.coef, self.x0, self.offset, self.newton = [], [], None, 0.0, 0

    def step(self, loop, state, report):
        self.newton += report.newton_iterations

    def output(self, loop, k, state):
        x0 = self.x0 = self.tracker.positions(state.u[loop.disc.system.n:])
        if not np.all(np.isfinite(x0)):
            raise GrowthError(f"the avalanche died out in part of the strip at t = {state.t:.4g}")
        self.times.append(state.t)
        self.coef.append(complex(self.proj @ x0))
        shift = 2 * int((np.mean(x0) - self.home) // (2 * self.dx))
        if shift >= self.nx // 4:  # the window must stay well inside the strip
            raise GrowthError(f"the front moved {shift} cells in one window; lower 'every'")
        if shift > 0:
            state.states[:] = [self.window.shift(u, shift) for u in state.states]
            self.tracker.previous = None
            self.offset += shift * self.dx
        report("sample", f"t = {state.t:.4g}: mode amplitude {abs(self.coef[-1]):.4g}", t=state.t,
               amplitude=abs(self.coef[-1]))


def _strip(q: float, dx: float, dy: float | None, length: float, half: bool, diagonals: str):
    """The strip of one wavelength 2 pi/q (half of it between walls, if ``half``) and ``length``
    downhill, outflow at x = 0 and inflow at its end: (domain, nx, ny, dy), ny even."""
    Ly = 2 * np.pi / q
    ny = max(2, 2 * round(Ly / (dx if dy is None else dy) / 2))  # even: the checkerboard's period
    dy = Ly / ny
    nx = round(length / dx)
    walls = dict(bottom="wall", top="wall") if half else {}
    dom = rectangle(nx * dx, Ly / 2 if half else Ly, dx, dy, diagonals=diagonals, left="outflow",
                    right="inflow", **walls)
    return dom, nx, ny, dy


def _projection(q: float, rows: np.ndarray, ny: int, half: bool) -> np.ndarray:
    """x0_hat(q) = (2/ny) sum_j x0_j exp(-i q y_j) over the ny rows of a period; on the half-strip,
    for x0 even in y, the same sum is (4/ny) sum_j w_j x0_j cos(q y_j) over its ny/2 + 1 rows,
    with weight 1/2 on the two wall rows: the weights of x0_j."""
    if not half:
        return np.exp(-1j * q * rows) * (2.0 / ny)
    w = np.ones(len(rows))
    w[[0, -1]] = 0.5
    return (4.0 / ny) * w * np.cos(q * rows) + 0j


def measure_adaptive(sol: Soliton, q: float, adapt: AdaptSettings, x_min: float | None = None,
                     x_max: float | None = None, shift: float = 0.05, start: str = "mode", t_end: float = 12.0,
                     fit_from: float = 0.4, every: float = 1.0, dt: float | None = None,
                     solver: str = "auto", scheme: SchemeSettings | None = None) -> GrowthMeasurement:
    """``measure`` on the walled half-strip [0, pi/q] with an adaptive mesh (adapt.py) instead of
    the moving window: the strip reaches V t_end + 2 buffers ahead of x_max, and the mesh follows
    the front. x0(y_j) is the A-centroid along the lines y_j (sampled at dx_fine / 2 spacing,
    the same points on every mesh); the rate is that of its cos(q y) coefficient. ``scheme``,
    ``dt``: as in ``measure``, the step chosen for the front's cells (``Adapter.dx_fine``).

    Parameters
    ----------
    sol, q, x_min, x_max, shift, start, t_end, fit_from, every, dt, solver, scheme
        As in ``measure``.
    adapt : AdaptSettings
        The adaptive mesh.

    Returns
    -------
    GrowthMeasurement
    """
    scheme = scheme or SchemeSettings()
    for name, val in (("q", q), ("every", every), ("t_end", t_end)):
        if not val > 0:
            raise GrowthError(f"{name} must be > 0, got {val}")
    W = np.pi / q
    x_min = float(sol.x[0]) if x_min is None else x_min
    x_max = float(sol.x[-1]) if x_max is None else x_max
    L = x_max - x_min + abs(sol.V) * t_end + 2 * adapt.buffer
    nyb = max(1, round(W / adapt.dx_max))
    nxb = int(np.ceil(L / adapt.dx_max))
    base = rectangle(nxb * adapt.dx_max, W, adapt.dx_max, W / nyb, diagonals="checker", left="outflow",
                     right="inflow", bottom="wall", top="wall")
    adapter = Adapter(base, adapt)
    scheme.warn_if_coarse(adapter.dx_fine)
    dt = step_for(sol.V, adapter.dx_fine, every) if dt is None else dt
    if not dt > 0:
        raise GrowthError(f"dt must be > 0, got {dt}")
    _warn_if_long(sol.V, dt, adapter.dx_fine)
    ny = nyb * 2**adapter.levels
    rows = np.arange(ny + 1) * (W / ny)
    wts = np.ones(ny + 1)
    wts[[0, -1]] = 0.5
    proj = (2.0 / ny) * wts * np.cos(q * rows)
    xs = np.arange(0.0, nxb * adapt.dx_max, 0.5 * adapter.dx_fine)
    X, Y = np.meshgrid(xs, rows)
    grid = np.array([np.clip(X.ravel(), 1e-9, xs[-1]), np.clip(Y.ravel(), 1e-9, W - 1e-9)])

    def setup(dom):
        S = P1System(dom, sol.params, scheme)
        u_D = np.concatenate([np.full(S.n, sol.h0), np.zeros(S.n)])
        stepper = BDF2(S, TimeOptions.fixed(dt, t_end),
                       SolverOptions(linear=solver), u_dirichlet=u_D)
        return Discretization(dom, S, stepper)

    def u_on(dom):
        return _initial(sol, q, start, shift, dom.dof_coords[0] + x_min, dom.dof_coords[1])

    dom = base
    for _ in range(3):
        dom = adapter.adapted(dom, u_on(dom))
    disc = setup(dom)
    state = disc.stepper.initial_state(u_on(dom))
    samples = _ModeSamples(disc, grid, xs, rows, proj, adapt.buffer)
    home = float(np.mean(samples.front(state.u)))
    loop = TimeLoop(disc, [samples], AdaptiveMesh(adapter, setup, (sol.h0, 0.0), check=False))
    t0 = time.perf_counter()
    # the samples' times (every, 2 every, ...) do not depend on when the mesh adapts
    state = loop.run(state, output_times(every, t_end, start=1))
    t, a = np.array(samples.times), np.abs(np.array(samples.coef))
    return GrowthMeasurement(q=q, **_rates(t, a, fit_from * t_end), times=t, amplitudes=a, sin_ratio=0.0,
                             V=float((np.mean(samples.x0) - home) / t_end), nodes=samples.nodes,
                             dx=adapter.dx_fine, dy=W / ny, steps=state.steps, newton_iterations=samples.newton,
                             seconds=time.perf_counter() - t0)


class _ModeSamples(Observer):
    """x0(y_j), the A-centroid along the lines y_j on a fixed grid of points, at every sample time,
    and its coefficient ``proj @ x0`` of the mode; Newton iterations and the largest mesh."""

    def __init__(self, disc, grid, xs, rows, proj, buffer):
        self.grid, self.xs, self.rows, self.proj, self.buffer = grid, xs, rows, proj, buffer
        self._sample(disc)
        self.nodes, self.newton, self.times, self.coef, self.x0 = disc.domain.mesh.p.shape[1], 0, [], [], None

    def _sample(self, disc):
        self.n = disc.system.n
        self.sample = sampling_matrix(disc.domain.mesh, self.grid, outside="zero") @ disc.domain.P

    def front(self, u):
        A = np.maximum(self.sample @ u[self.n:], 0.0).reshape(len(self.rows), len(self.xs))
        return (A * self.xs).sum(1) / A.sum(1)

    def step(self, loop, state, report):
        self.newton += report.newton_iterations

    def remeshed(self, loop, adaptation):
        self._sample(loop.disc)
        self.nodes = max(self.nodes, adaptation.nodes)

    def output(self, loop, k, state):
        x0 = self.x0 = self.front(state.u)
        if not np.all(np.isfinite(x0)):
            raise GrowthError(f"the avalanche died out in part of the strip at t = {state.t:.4g}")
        if np.mean(x0) > self.xs[-1] - self.buffer:
            raise GrowthError("the front reached the end of the strip; a longer t_end needs a longer strip")
        self.times.append(state.t)
        self.coef.append(complex(self.proj @ x0))
        report("sample", f"t = {state.t:.4g}: mode amplitude {abs(self.coef[-1]):.4g}", t=state.t,
               amplitude=abs(self.coef[-1]))
