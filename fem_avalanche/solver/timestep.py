"""Implicit time stepping: variable-step BDF2 (started by backward Euler), coupled Newton.

Each step solves, for u = (h, A) at t_{n+1} = t_n + k, with omega = k / k_{n-1},

    M (a0 u + a1 u_n + a2 u_{n-1}) / k + F(u) = b(t_{n+1}),
    a0 = (1 + 2 omega) / (1 + omega),  a1 = -(1 + omega),  a2 = omega^2 / (1 + omega),

(the first step: backward Euler, a0 = 1, a1 = -1, a2 = 0), with inflow rows replaced by
u = u_D. The load b(t) is zero unless a ``source`` is given (manufactured solutions).
Newton uses the exact Jacobian a0 M / k + dF/du, halves the step while the residual
grows, and stops when the weighted update ||du / (atol + rtol |u|)||_inf <= newton_tol, or when
the contraction theta bounds what is left, theta / (1 - theta) |du_k| <= newton_tol (the last
solve would only confirm it). From the second iteration on theta = |du_k| / |du_k-1|. At the
first, theta is predicted from the residual's decrease, theta_1 = c |R_1| / |R_0|, with
c = theta_2 / (|R_1| / |R_0|) observed on a recent step that iterated twice (as CVODE and RADAU5
carry the contraction over): such a step costs one linear solve. After ``RATIO_STEPS`` steps
without a new c, a step iterates at least twice to measure it again. Only on closed domains: there
the mass balance is linear in u and holds exactly after any iterate; with an outflow it holds to
the Newton residual, which a second iteration makes negligible.

Local error (Milne device): with the quadratic extrapolant u_p through the last three states,
    err ~ r / (1 + r) ||u - u_p||,   r = k (1 + omega) / ((1 + 2 omega)(k + k_{n-1} + k_{n-2})),
in the same weighted max-norm. A step with err > 1 or a failed Newton solve is rejected and
retried with a smaller k; k never grows by more than ``max_growth`` (< 1 + sqrt 2, BDF2's
zero-stability bound for increasing steps).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from ..config.settings import SolverOptions, TimeOptions
from ..errors import SolveError
from .assembly import P1System
from .backend import linear_solver
from .linalg import LinearSolveError


def bdf_coefficients(times) -> tuple[float, float, float]:
    """(a0, a1, a2) of the step that ends at times[-1]: backward Euler if it is the first."""
    if len(times) < 3:
        return 1.0, -1.0, 0.0
    w = (times[-1] - times[-2]) / (times[-2] - times[-3])
    return (1 + 2 * w) / (1 + w), -(1 + w), w * w / (1 + w)


# A step may skip Newton's second solve (its contraction predicted) only if the prediction's
# factor c was measured within this many steps: CVODE likewise resets its rate estimate when it
# refreshes the Jacobian, at most every 20 steps.
RATIO_STEPS = 20


class NewtonError(SolveError):
    pass


class TimeStepError(SolveError):
    """The step size fell below dt_min: the run cannot continue (the last good state is kept)."""


@dataclass(frozen=True)
class NewtonReport:
    """One Newton solve: iterations, GMRES iterations, the residual norms (the first is the
    predictor's), and theta, the contraction of the second iteration (None where not measured)."""
    newton: int
    krylov: int
    residuals: list
    ratio: float | None = None


class NewtonSolve(NamedTuple):
    """``solve_step``'s result: the new state u and how Newton got there."""
    u: np.ndarray
    report: NewtonReport


@dataclass
class StepReport:
    """What one accepted step did.

    Attributes
    ----------
    t, dt : float
        The time reached and the step taken.
    newton_iterations, krylov_iterations : int
        Newton's and the Krylov solver's iterations, over the accepted attempt.
    residuals : list of float
        Newton's residual norms (the first is the predictor's).
    error : float
        The step's error estimate (weighted max-norm; <= 1 accepted).
    rejected : int
        Attempts rejected before this one.
    A_min_raw : float
        The smallest A before clipping.
    seconds : float
        Wall time of the step.
    solved : ndarray or None
        Newton's u where clipping changed it.
    """
    t: float
    dt: float
    newton_iterations: int
    krylov_iterations: int
    residuals: list
    error: float
    rejected: int
    A_min_raw: float
    seconds: float
    solved: np.ndarray | None = None  # Newton's u where clipping changed it (the fluxes are its)


@dataclass
class State:
    """What a restart needs: the last three (t, u) and the proposed next step.

    Attributes
    ----------
    times, states : list
        The last (at most three) times and states u = (h, A), oldest first.
    dt_next : float
        The step proposed next.
    steps, rejected : int
        Accepted steps and rejected attempts so far.
    error : float
        The last accepted step's error estimate (for the PI controller).
    newton_ratio : float
        c = theta_2 / (|R_1| / |R_0|) of the last step that iterated twice.
    ratio_age : int
        Steps since it was measured.
    """

    times: list
    states: list
    dt_next: float
    steps: int = 0
    rejected: int = 0
    error: float = 1.0  # last accepted error estimate, for the PI controller
    newton_ratio: float = math.inf  # c = theta_2 / (|R_1| / |R_0|) of the last step that iterated twice
    ratio_age: int = 0  # steps since newton_ratio was measured

    @property
    def t(self) -> float:
        return self.times[-1]

    @property
    def u(self) -> np.ndarray:
        return self.states[-1]

    def save(self) -> dict:
        """The checkpoint's arrays of the state: times (k,) and states (k, 2n), k <= 3, the next
        step, the counters and Newton's contraction record."""
        return dict(times=np.array(self.times), states=np.array(self.states), dt_next=self.dt_next, steps=self.steps,
                    rejected=self.rejected, error=self.error, newton_ratio=self.newton_ratio, ratio_age=self.ratio_age)

    @classmethod
    def restore(cls, ck: dict) -> "State":
        """The state ``save`` wrote."""
        return cls(times=[float(t) for t in ck["times"]], states=list(ck["states"]), dt_next=float(ck["dt_next"]),
                   steps=int(ck["steps"]), rejected=int(ck["rejected"]), error=float(ck["error"]),
                   newton_ratio=float(ck["newton_ratio"]), ratio_age=int(ck["ratio_age"]))


@dataclass
class BDF2:
    """The stepper. ``linear`` defaults to the LinearSolver that ``solver`` describes; the mass
    matrices are those of the system's scheme (``system.scheme``).

    ``u_dirichlet``: the values held at the inflow nodes, as a full-length vector (only its
    Dirichlet entries are read) or a pair (h_in, A_in); a domain with an inflow needs it.

    Parameters
    ----------
    system : P1System
        F(u), its Jacobian and the scheme's masses.
    time : TimeOptions
        The steps: t_end, the error control's tolerances, the step's bounds.
    solver : SolverOptions
        Newton's and the linear solver's settings.
    u_dirichlet : ndarray or (float, float), optional
        The values held at the inflow nodes.
    source : callable, optional
        t -> the load b(t), length 2n (manufactured solutions).
    linear : LinearSolver, optional
        The linear solver (default: the one ``solver`` describes).
    """

    system: P1System
    time: TimeOptions = field(default_factory=TimeOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)
    u_dirichlet: np.ndarray | tuple | None = None
    source: Callable[[float], np.ndarray] | None = None  # t -> load vector b(t), length 2n
    linear: Any = None  # a LinearSolver or PETScLinearSolver (backend.linear_solver); built from ``solver`` if None

    def __post_init__(self):
        S = self.system
        self.M = np.concatenate([S.mass, S.mass])
        # the consistent mass matrix of an equation, or None: the lumped one (the vector M)
        # (on a rank's elements only, J's: consistent_mass; M x for the residual: the whole mesh's)
        self.M_h = S.consistent_mass if S.scheme.mass_h == "consistent" else None
        self.M_A = S.consistent_mass if S.scheme.mass_A == "consistent" else None
        d = S.dirichlet
        # the held inflow rows of a consistent h-mass: their M_h dh/dt is inflow (boundary_fluxes)
        self._M_h_inflow = self.M_h[d] if self.M_h is not None and len(d) else None
        self.bc = np.concatenate([d, d + S.n])
        V = S.space  # the mesh's constants that Newton and the inflow's balance take, summed over every rank
        self._mass_total = V.sum(V.own(S.mass))
        self._inflow_anywhere = S.scheme.mass_h == "consistent" and V.sum(len(d)) > 0
        self._bc_entries = np.isin(S.rows, d)  # CSR data entries in Dirichlet rows
        if self.linear is None:
            self.linear = linear_solver(self.solver)
        if len(d):
            if self.u_dirichlet is None:
                raise ValueError(f"BDF2: the domain holds {len(d)} inflow nodes; give u_dirichlet, the values"
                                 " held there (a full vector or a pair (h_in, A_in))")
            if isinstance(self.u_dirichlet, tuple):
                h_in, A_in = self.u_dirichlet
                self.u_dirichlet = np.concatenate([np.full(S.n, float(h_in)), np.full(S.n, float(A_in))])
            if np.shape(self.u_dirichlet) != (2 * S.n,):
                raise ValueError(f"BDF2: u_dirichlet must have length 2n = {2 * S.n}")

    # -- public --------------------------------------------------------------------------------
    def initial_state(self, u0: np.ndarray, t0: float = 0.0) -> State:
        u0 = self.apply_dirichlet_values(np.array(u0, dtype=float))
        return State(times=[t0], states=[u0], dt_next=self.time.dt_init)

    def apply_dirichlet_values(self, u):
        if len(self.bc):
            u[self.bc] = self.u_dirichlet[self.bc]
        return u

    def advance(self, state: State, t_target: float | None = None, on_step=None) -> State:
        """Step until t_target (default ``time.t_end``; hit exactly), calling on_step(state, report)
        after each step; if it returns True, return early (so that the caller can adapt the mesh)."""
        if t_target is None:
            t_target = self.time.t_end
        while t_target - state.t > 1e-12 * max(1.0, abs(t_target)):
            remaining = t_target - state.t
            dt = state.dt_next
            if remaining <= 1.05 * dt or (remaining < 2.0 * dt and 0.5 * remaining < self.time.dt_min):
                dt = remaining  # never split into steps below dt_min
            elif remaining < 2.0 * dt:
                dt = 0.5 * remaining  # two equal steps instead of a sliver
            state, report = self.step(state, dt)
            if on_step is not None and on_step(state, report):
                break
        return state

    def step(self, state: State, dt: float) -> tuple[State, StepReport]:
        """One accepted step (retrying with smaller dt as needed)."""
        opts = self.time
        rejected = 0
        start = time.perf_counter()
        floor = min(opts.dt_min, dt)  # a last step to an output time may be shorter than dt_min
        while True:
            if dt < floor:
                raise TimeStepError(f"time step {dt:.3e} fell below time.dt_min = {opts.dt_min:.1e}"
                                    f" at t = {state.t:.6g}")
            try:
                u, rep = self.solve_step(state, dt)
            except (NewtonError, LinearSolveError) as exc:
                rejected += 1
                self.last_failure = str(exc)
                dt *= 0.25
                continue
            err = self._error(state, u, dt)
            if opts.adaptive and err > 1.0:
                rejected += 1
                dt *= max(0.2, 0.9 * err ** (-1.0 / 3.0))
                continue
            break
        dt_next = dt
        if opts.adaptive and np.isfinite(err) and err > 0:
            # PI step-size control (Gustafsson): smoother than err^(-1/3) alone, fewer rejections.
            e = max(err, 1e-10)
            factor = 0.9 * e ** (-0.7 / 3.0) * max(state.error, 1e-10) ** (0.4 / 3.0)
            dt_next = dt * min(opts.max_growth, max(0.2, factor))
        dt_next = min(dt_next, opts.dt_max, opts.max_growth * dt)
        V = self.system.space
        a_min = V.min(V.own(u[self.system.n:]))
        solved = None
        if self.solver.clip_negative_A and a_min < 0.0:
            solved = u.copy()
            np.maximum(u[self.system.n:], 0.0, out=u[self.system.n:])
        new = State(times=(state.times + [state.t + dt])[-3:], states=(state.states + [u])[-3:],
                    dt_next=dt_next, steps=state.steps + 1, rejected=state.rejected + rejected,
                    error=float(err) if np.isfinite(err) and err > 0 else state.error,
                    newton_ratio=state.newton_ratio if rep.ratio is None else rep.ratio,
                    ratio_age=0 if rep.ratio is not None else state.ratio_age + 1)
        report = StepReport(t=new.t, dt=dt, newton_iterations=rep.newton, krylov_iterations=rep.krylov,
                            residuals=rep.residuals, error=float(err), rejected=rejected,
                            A_min_raw=a_min, seconds=time.perf_counter() - start, solved=solved)
        return new, report

    # -- internals -----------------------------------------------------------------------------
    def coefficients(self, state: State, dt: float):
        """BDF coefficients (a0, a1, a2) for a step of size dt from this history."""
        return bdf_coefficients(state.times[-2:] + [state.t + dt])

    def _predictor(self, state: State, dt: float):
        """Extrapolation of the history to t + dt (quadratic if three states are known)."""
        ts, us = state.times, state.states
        t = ts[-1] + dt
        if len(ts) == 1:
            return us[-1].copy()
        pred = np.zeros_like(us[-1])
        for i, ti in enumerate(ts):
            li = np.prod([(t - tj) / (ti - tj) for j, tj in enumerate(ts) if j != i])
            pred += li * us[i]
        return pred

    def _error(self, state: State, u, dt) -> float:
        if len(state.times) < 3:
            return 0.0 if self.time.adaptive else float("nan")
        k1 = state.times[-1] - state.times[-2]
        k2 = state.times[-2] - state.times[-3]
        w = dt / k1
        r = dt * (1 + w) / ((1 + 2 * w) * (dt + k1 + k2))
        return r / (1 + r) * self.weighted_norm(u - self._predictor(state, dt), u)

    def weighted_norm(self, du, u) -> float:
        V = self.system.space
        du, u = V.own(du), V.own(u)
        return V.max(np.abs(du) / (self.time.atol + self.time.rtol * np.abs(u)))

    def history(self, state: State, dt: float):
        """What the residual of a step of size dt from this state needs: (a0, (u_n, back, load))."""
        a0, _, a2 = self.coefficients(state, dt)
        return a0, (state.u, a2 * (state.states[-2] - state.u) if a2 else 0.0,
                    self.source(state.t + dt) if self.source is not None else 0.0)

    def residual(self, u, hist, a0, dt, jacobian=True):
        """R(u) = M (a0 (u - u_n) + back) / dt + F(u) - load (inflow rows: u - u_D), and its
        Jacobian blocks if asked; ``hist`` and ``a0`` come from ``history``."""
        S = self.system
        F, B = S.evaluate(u, jacobian=jacobian)
        un, back, load = hist
        # a0 u + a1 u_n + a2 u_{n-1} written with a1 = -(a0 + a2): a still state has R = 0 exactly
        R = self._mass_times(a0 * (u - un) + back) / dt + F - load
        if len(self.bc):
            R[self.bc] = u[self.bc] - self.u_dirichlet[self.bc]
        if B is not None:
            c = a0 / dt
            for K, M in ((B.hh, self.M_h), (B.AA, self.M_A)):
                if M is None:
                    K.data[S.diag] += c * S.mass
                else:  # the same pattern: entry by entry
                    K.data += c * S.consistent_mass.data
            if len(self.bc):
                for K in (B.hh, B.hA, B.Ah, B.AA):
                    K.data[self._bc_entries] = 0.0
                B.hh.data[S.diag[S.dirichlet]] = 1.0
                B.AA.data[S.diag[S.dirichlet]] = 1.0
        return R, B

    def boundary_fluxes(self, state: State, rep: StepReport | None = None) -> tuple[float, float]:
        """(inflow, outflow) mass rates at the state's last step (``P1System.boundary_fluxes``), of
        the u Newton solved (``rep.solved``, before A was clipped: the outflow's mobility takes the
        edge mean of A, then A+). With a consistent h-mass the held inflow rows couple to their free
        neighbours, so the inflow also carries the held rows' sum of M_h dh/dt (the step's BDF
        derivative): then d/dt int h = inflow - outflow holds to the Newton residual."""
        solved = rep.solved if rep is not None and rep.solved is not None else state.u
        inflow, outflow = self.system.boundary_fluxes(solved)
        V, S = self.system.space, self.system
        if self._inflow_anywhere and len(state.times) >= 2:
            held = 0.0  # on a distributed mesh, some ranks hold none of the inflow
            if self._M_h_inflow is not None:
                a0, _, a2 = bdf_coefficients(state.times)
                hs = [u[: S.n] for u in state.states]
                rate = a0 * (hs[-1] - hs[-2]) + (a2 * (hs[-3] - hs[-2]) if a2 else 0.0)  # as in the residual
                owned = (S.dirichlet < len(V.own(rate))).astype(float)  # the owned rows
                held = float(((self._M_h_inflow @ rate) * owned).sum())
            inflow += V.sum(held) / (state.times[-1] - state.times[-2])
        return inflow, outflow

    def _mass_times(self, x: np.ndarray) -> np.ndarray:
        """M x, M = diag(M_h, M_A): lumped (a vector) or consistent (a matrix) per equation."""
        if self.M_h is None and self.M_A is None:
            return self.M * x
        n = self.system.n
        h = self.M[:n] * x[:n] if self.M_h is None else self.M_h @ x[:n]
        A = self.M[n:] * x[n:] if self.M_A is None else self.M_A @ x[n:]
        return np.concatenate([h, A])

    def solve_step(self, state: State, dt: float) -> NewtonSolve:
        """Newton for one step of size dt (no error control)."""
        S, opts, V = self.system, self.solver, self.system.space
        a0, hist = self.history(state, dt)
        u = self._predictor(state, dt)
        u[S.n:] = np.maximum(u[S.n:], 0.0)
        if V.min(V.own(u[: S.n])) <= 0:
            u = state.u.copy()
        u = self.apply_dirichlet_values(u)
        self.linear.new_step(dt)
        R, J = self.residual(u, hist, a0, dt, True)
        residuals = [V.norm(V.own(R))]
        krylov, previous, eta, ratio = 0, None, opts.krylov_forcing, None
        for it in range(1, opts.newton_max_iter + 1):
            if it > 1:  # Eisenstat-Walker (choice 2): as tight as the residual's own decrease needs
                eta = min(opts.krylov_forcing, max(0.9 * (residuals[-1] / residuals[-2]) ** 2, 0.9 * eta**2))
            du, lin = self.linear.solve(J, -R, rtol=eta)
            krylov += lin.iterations
            if S.closed:
                # Make the correction satisfy the linearized mass balance exactly
                # (sum of h-rows is linear in h), so an inexact Krylov solve cannot leak mass.
                c = a0 / dt
                # one reduction for both sums (R's h-rows, M du_h)
                sums = V.add(np.array([np.sum(V.own(R[: S.n])), V.own(S.mass) @ V.own(du[: S.n])]))
                du[: S.n] -= (sums[0] + c * sums[1]) / (c * self._mass_total)
            s, rnorm = 1.0, residuals[-1]
            while True:
                trial = u + s * du
                h_t, A_t = V.own(trial[: S.n]), V.own(trial[S.n:])
                ok = V.all(np.all(np.isfinite(h_t)) and np.all(np.isfinite(A_t)) and h_t.min() > 0)
                if ok:
                    w = self.weighted_norm(du, trial)
                    # Converged if this update is below the tolerance, or if the contraction theta
                    # predicts that all later ones add up to less: theta / (1 - theta) |du_k| <= tol
                    # (so no solve is spent only to confirm it).
                    theta = w / previous if previous else 1.0
                    converged = s == 1.0 and (w <= opts.newton_tol or _bounded(theta, w, opts.newton_tol))
                    predict = (it == 1 and s == 1.0 and not converged and S.closed
                               and state.ratio_age < RATIO_STEPS and math.isfinite(state.newton_ratio))
                    R_t, J_t = self.residual(trial, hist, a0, dt, not (converged or predict))
                    r_t = V.norm(V.own(R_t))
                    if predict:  # theta_1 from the residual's decrease, scaled as on the last step
                        converged = _bounded(state.newton_ratio * r_t / rnorm, w, opts.newton_tol)
                    if r_t < rnorm or converged or s < 1.0 / 8.0:
                        if J_t is None and not converged:
                            J_t = self.residual(trial, hist, a0, dt, True)[1]
                        break
                s *= 0.5
                if s < 1.0 / 64.0:
                    raise NewtonError(f"Newton line search failed at iteration {it} (residual {rnorm:.3e})")
            if it == 2 and previous and s == 1.0 and residuals[1] > 0:
                ratio = theta * residuals[0] / residuals[1]
            u, R, J = trial, R_t, J_t
            previous = w if s == 1.0 else None
            residuals.append(r_t)
            if converged:
                return NewtonSolve(u, NewtonReport(it, krylov, residuals, ratio))
        raise NewtonError(f"Newton did not converge in {opts.newton_max_iter} iterations; residuals {residuals}")


def _bounded(theta: float, w: float, tol: float) -> bool:
    """Whether the updates after one of size w, contracting by theta, add up to at most tol."""
    return theta < 1.0 and theta / (1.0 - theta) * w <= tol
