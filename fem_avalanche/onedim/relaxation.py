"""A first guess for a soliton: relaxation of the time-dependent model in the co-moving frame."""
from __future__ import annotations

import numpy as np
from scipy.integrate import trapezoid

from ..config.settings import Initial, Parameters, SolverOptions, TimeOptions
from ..constants import LINE_X_MIN
from ..meshing.domain import rectangle
from ..solver.assembly import P1System
from ..solver.timestep import BDF2, TimeStepError
from .steady import Soliton, SolitonError


def relax(params: Parameters, h0: float, dx: float = 0.5, x_min: float = LINE_X_MIN, x_max: float = 30.0,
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
            log.append((state.t, x_new, S.frame_velocity, float(trapezoid(h - h0, x)), float(h[0])))
        xf = x_new
    if S.frame_velocity <= 0:
        raise SolitonError(f"relaxation ended with frame velocity {S.frame_velocity:.3g} <= 0 (h0 = {h0:g})")
    return x - xf, h, A, S.frame_velocity
