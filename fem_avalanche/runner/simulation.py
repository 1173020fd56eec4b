"""A run, set up from a config: config -> mesh -> model -> stepper -> output.

``Simulation(cfg).run(out_dir)`` writes ``fields.pvd`` + ``fields_*.vtu`` every
``output.interval``, a ``diagnostics.csv`` row per accepted step, the resolved ``config.toml``
and a ``checkpoint.npz`` at every output; ``run(out_dir, restart=True)`` continues from it.
If the time step collapses, the last accepted state is written out and checkpointed before the
error is raised, so nothing computed is lost.
"""
from __future__ import annotations

import csv
import dataclasses
import math
import os
import time

import numpy as np

from ..config import fields as fields_mod
from ..config import loader as config_mod
from ..config.loader import Config
from ..errors import InputError, SolveError, check_stop, cooperative_stop, interrupted
from ..files import atomic_text, write_csv
from ..meshing import domain as mesh_mod
from ..meshing.adapt import Adapter, AdaptError, base_domain
from ..meshing.transfer import Transfer, dof_sizes, transfer_errors
from ..solver.assembly import P1System, lumped_mass
from ..solver.timestep import BDF2, State, TimeStepError, bdf_coefficients
from .analysis import FrontAnalysis, FrontTracker, fit_slope
from .output import (
    CHECKPOINT,
    DIAGNOSTICS,
    FRONT,
    STOPPED,
    DiagnosticsLog,
    SeriesWriter,
    count_rows,
    load_checkpoint,
    load_front,
    read_diagnostics,
    run_lock,
    save_checkpoint,
    save_front,
)

COLUMNS = ["step", "t", "dt", "mass", "mass_drift", "flux_in", "flux_out", "mass_balance",
           "h_min", "h_max", "A_max", "A_min_raw",
           "centroid_x_mean", "centroid_x_rms", "x0_mean", "x0_rms", "x0_q_dominant", "fingers", "m_mean", "m_rms",
           "newton_iterations", "krylov_iterations", "residual",
           "error_estimate", "rejected", "nodes", "wall_seconds"]


ADAPTATIONS = "adaptations.csv"  # one row per mesh adaptation of an adaptive run
ADAPT_COLUMNS = ["t", "step", "nodes_before", "nodes", "transfer_error", "seconds"]
KEEP_PASSES = 3  # meshes made again with kept sizes, at most, per adaptation


class RunError(SolveError):
    """The run stopped; its last state is saved (message says where)."""


class Simulation:
    """A run: ``Simulation(cfg).run(out_dir)``; afterwards ``state`` holds the final state.

    ``cfg``: a ``config.Config`` (or a path to a TOML file). ``h`` and ``A`` give the current
    fields on the dofs; ``domain.dof`` maps them to the mesh's nodes.
    """

    def __init__(self, cfg: Config | str):
        if isinstance(cfg, str):
            cfg = config_mod.load(cfg)
        self.cfg = cfg
        self.params = cfg.parameters
        self.initial = cfg.initial
        self.adapter = None
        if cfg.adapt.enabled:
            self.adapter = Adapter(base_domain(cfg.mesh, cfg.adapt), cfg.adapt)
            domain = self.adapter.base
            for _ in range(3):  # the stripe, sampled on ever better meshes
                domain = self.adapter.adapted(domain, cfg.initial(domain))
        else:
            domain = mesh_mod.from_settings(cfg.mesh)
        self._build(domain)
        self.u0 = self._initial_state()
        self.state: State | None = None

    def _build(self, domain):
        """Mesh-dependent parts: fields, system, stepper."""
        cfg = self.cfg
        self.domain = domain
        self.fields = fields_mod.evaluate(cfg.fields.expressions(), domain.dof_coords)
        self.point_fields = {k: v[domain.dof] for k, v in self.fields.items()}  # written with h and A
        self.system = S = P1System(domain, self.params, fields=self.fields)
        self.stepper = BDF2(S, cfg.time, cfg.solver, u_dirichlet=self.inflow_values)

    @property
    def inflow_values(self) -> tuple[float, float]:
        """(h, A) held at inflow nodes: boundary.h_in (default: the layer's h0) and A = 0."""
        return self.cfg.boundary.h_in or self.initial.h0, 0.0

    def _adapt(self, state: State) -> tuple[State, dict]:
        """The state (all its BDF2 history) on a mesh adapted to it, mass kept (transfer.Transfer), and
        the row of adaptations.csv. Where the new mesh changes h or A at an old dof by more than
        adapt.transfer_tol, the old size there is kept (Adapter.keep_sizes) and the mesh made again."""
        start = time.perf_counter()
        old, S_old = self.domain, self.system
        opts, tol = self.cfg.time, self.cfg.adapt.transfer_tol
        new = self.adapter.adapted(old, state.u)
        for attempt in range(KEEP_PASSES + 1):
            # a mesh on trial needs only its mass and inflow dofs: the system is built for the one kept
            mass, held = lumped_mass(new), new.boundary_dofs("inflow")
            T = Transfer(old, new)
            last = self._hold_inflow(T(state.u, S_old.mass, mass, held=held), held)
            err = transfer_errors(old, new, state.u, last, opts.atol, opts.rtol)
            bad = err > tol
            if not tol or not bad.any() or attempt == KEEP_PASSES:
                break
            self.adapter.keep_sizes(old.dof_coords[:, bad], dof_sizes(old)[bad])
            new = self.adapter.adapted(old, state.u, again=True)
        self._build(new)
        states = [self._hold_inflow(T(u, S_old.mass, mass, held=held), held) for u in state.states[:-1]]
        row = dict(t=state.t, step=state.steps, nodes_before=old.mesh.p.shape[1], nodes=new.mesh.p.shape[1],
                   transfer_error=float(err.max(initial=0.0)), seconds=time.perf_counter() - start)
        return dataclasses.replace(state, states=states + [last]), row

    def _hold_inflow(self, u: np.ndarray, held: np.ndarray) -> np.ndarray:
        """u with the inflow values the stepper holds (h_in, A = 0; BDF2.apply_dirichlet_values)."""
        n = len(u) // 2
        u[held], u[n + held] = self.inflow_values
        return u

    def _initial_state(self) -> np.ndarray:
        """u0 of [initial], refused if the stripe lies off the mesh or is too narrow for it."""
        ini, dom = self.initial, self.domain
        x0, x1, _, _ = dom.bbox
        if not 0.0 <= ini.x_center <= x1 - x0:
            raise InputError(f"initial.x_center = {ini.x_center:g} lies outside the mesh (0 to {x1 - x0:g}"
                             " from its left end)")
        u0 = ini(dom)
        A_max = float(u0[dom.ndof:].max()) if dom.ndof else 0.0
        if ini.A0 > 0 and A_max < 0.5 * ini.A0 * (1 - ini.noise):
            raise InputError(f"the mesh ({dom.describe().split(':')[0]}) does not resolve the initial stripe"
                             f" (initial.width = {ini.width:g}): its largest nodal A is {A_max:.3g} of A0 ="
                             f" {ini.A0:g}; refine mesh.dx")
        return u0

    @property
    def h(self) -> np.ndarray:
        return self.state.u[: self.system.n]

    @property
    def A(self) -> np.ndarray:
        return self.state.u[self.system.n:]

    def front_analysis(self) -> FrontAnalysis:
        """The leading-edge analysis on this mesh (on an adaptive one: lines and spacing of the base)."""
        a, lines, spacing = self.cfg.analysis, self.cfg.analysis.lines or None, None
        if self.adapter is not None:
            lines = lines or FrontAnalysis.default_lines(self.adapter.base)
            spacing = 0.5 * self.adapter.dx_fine
        return FrontAnalysis(self.domain, a.front_threshold, a.front_field, self.initial.h0, lines, spacing)

    def front_tracker(self) -> FrontTracker:
        strips = FrontTracker.default_strips(self.adapter.base) if self.adapter else None
        return FrontTracker(self.domain, self.system.mass, strips)

    def output_times(self, start_index: int):
        """(k, t_k = k interval) from start_index on, below t_end, then (k, t_end)."""
        dt, t_end = self.cfg.output.interval, self.cfg.time.t_end
        k = start_index
        while k * dt < t_end - 1e-9 * dt:
            yield k, k * dt
            k += 1
        yield k, t_end

    def _next_output(self, t: float, entries: list) -> int:
        """The first output index due after a checkpoint at t (the interval may have changed)."""
        dt, eps = self.cfg.output.interval, 1e-9 * max(1.0, t)
        k = max(0, math.ceil((t - eps) / dt))
        if entries and entries[-1][0] >= min(k * dt, self.cfg.time.t_end) - eps:
            k += 1
        return k

    def restore(self, out_dir: str):
        """The checkpoint, checked against this mesh, this config and the files it refers to."""
        ck = load_checkpoint(out_dir)
        path = os.path.join(out_dir, CHECKPOINT)
        if (self.adapter is not None) != ("mesh_p" in ck):
            raise InputError(f"{path} was written {'without' if self.adapter else 'with'} an adaptive mesh,"
                             f" and adapt.enabled is {str(self.adapter is not None).lower()}: not this run's")
        if self.adapter is not None:
            try:
                domain = self.adapter.domain_of(ck["mesh_p"], ck["mesh_t"])
            except (InputError, IndexError, ValueError) as exc:
                raise InputError(f"{path}: its adaptive mesh is not one of this base mesh ({exc})") from None
            self._build(domain)
            self.adapter.core, self.adapter.adaptations = ck["adapt_core"], int(ck["adapt_count"])
            self.adapter.keep = ck.get("adapt_keep", np.zeros((3, 0)))  # older checkpoints kept none
        S = self.system
        state = State(times=[float(t) for t in ck["times"]], states=list(ck["states"]),
                      dt_next=float(ck["dt_next"]), steps=int(ck["steps"]), rejected=int(ck["rejected"]),
                      error=float(ck["error"]), newton_ratio=float(ck.get("newton_ratio", np.inf)),
                      ratio_age=int(ck.get("ratio_age", 0)))
        if state.u.shape != (2 * S.n,):
            raise InputError(f"{path} has {state.u.shape[0]} unknowns, this mesh {2 * S.n}: not this run's")
        if not self.cfg.time.t_end > state.t * (1 + 1e-12):
            raise InputError(f"time.t_end = {self.cfg.time.t_end:g} is not after the checkpoint's"
                             f" t = {state.t:g} ({path})")
        entries = list(zip(ck["entry_t"].tolist(), ck["entry_file"].tolist()))
        for _, name in entries:
            if not os.path.isfile(os.path.join(out_dir, name)):
                raise InputError(f"{os.path.join(out_dir, name)}: missing, but fields.pvd of the checkpointed run"
                                 " lists it; restore it or start a new run")
        rows = count_rows(os.path.join(out_dir, DIAGNOSTICS))
        if rows < state.steps:
            raise InputError(f"{os.path.join(out_dir, DIAGNOSTICS)} has {rows} rows, the checkpoint {state.steps}"
                             " steps: restore it or start a new run")
        return ck, state, entries

    def run(self, out_dir: str, restart: bool = False, progress=None) -> dict:
        """Run to time.t_end (or continue from DIR/checkpoint.npz); the directory is locked meanwhile."""
        os.makedirs(out_dir, exist_ok=True)
        with run_lock(out_dir):
            return self._run(out_dir, restart, progress)

    def _run(self, out_dir: str, restart: bool, progress) -> dict:
        wall0 = time.perf_counter()
        if restart:
            ck, state, entries = self.restore(out_dir)
        tracker, edge = self.front_tracker(), self.front_analysis()
        if restart:
            tracker.previous = ck["front"] if ck["front"].size else None
            edge.previous = ck["edge"] if ck.get("edge", np.zeros(0)).size else None  # older checkpoints lack it
            front_t, front_x0 = [], []
            if os.path.exists(os.path.join(out_dir, FRONT)):
                fr = load_front(out_dir)
                keep = fr["t"] <= state.t * (1 + 1e-12)
                front_t, front_x0 = list(fr["t"][keep]), list(fr["x0"][keep])
            writer = SeriesWriter(out_dir, self.domain, entries)
            mass0, wall_before = float(ck["mass0"]), float(ck["wall"])
            next_out = self._next_output(state.t, entries)
            discharge = list(ck["discharge"]) if "discharge" in ck else [0.0, 0.0]  # older checkpoints lack it
            since = int(ck["adapt_since"]) if "adapt_since" in ck else 0
            log = DiagnosticsLog(os.path.join(out_dir, DIAGNOSTICS), COLUMNS, keep_rows=state.steps)
        else:
            S, dom = self.system, self.domain
            state = self.stepper.initial_state(self.u0)
            writer = SeriesWriter(out_dir, dom)
            mass0, next_out, wall_before, since = S.total_mass(state.u), 0, 0.0, 0
            discharge = [0.0, 0.0]
            log = DiagnosticsLog(os.path.join(out_dir, DIAGNOSTICS), COLUMNS)
            tracker.summary(state.u[S.n:])
            x0 = edge.positions(state.u[: S.n][dom.dof], state.u[S.n:][dom.dof])
            front_t, front_x0 = [state.t], [x0]
        atomic_text(os.path.join(out_dir, "config.toml"), self.cfg.to_toml())
        stale = os.path.join(out_dir, STOPPED)
        if os.path.exists(stale):
            os.unlink(stale)
        latest = [state]  # the last accepted state, whatever stops the run
        adaptations = []
        if self.adapter is not None and not restart:  # a new run: no rows from an earlier one
            write_csv(os.path.join(out_dir, ADAPTATIONS), adaptations, ADAPT_COLUMNS)
        if restart and os.path.exists(os.path.join(out_dir, ADAPTATIONS)):
            with open(os.path.join(out_dir, ADAPTATIONS)) as f:
                adaptations = [r for r in csv.DictReader(f) if int(r["step"]) <= state.steps]

        def checkpoint(state):
            save_front(out_dir, front_t, edge.y, front_x0)
            self.stepper.linear.reset()  # the restarted run starts from fresh hierarchies too
            mesh = {}
            if self.adapter is not None:
                core = self.adapter.core if self.adapter.core is not None else np.zeros((2, 0))
                mesh = dict(mesh_p=self.domain.mesh.p, mesh_t=self.domain.mesh.t, adapt_core=core,
                            adapt_keep=self.adapter.keep, adapt_count=self.adapter.adaptations, adapt_since=since)
            save_checkpoint(out_dir, times=np.array(state.times), states=np.array(state.states),
                            dt_next=state.dt_next, steps=state.steps, rejected=state.rejected, error=state.error,
                            newton_ratio=state.newton_ratio, ratio_age=state.ratio_age,
                            front=tracker.previous if tracker.previous is not None else np.zeros(0),
                            edge=edge.previous if edge.previous is not None else np.zeros(0),
                            entry_t=np.array([e[0] for e in writer.entries]),
                            entry_file=np.array([e[1] for e in writer.entries]),
                            mass0=mass0, discharge=np.array(discharge),
                            wall=wall_before + time.perf_counter() - wall0, **mesh)

        def on_step(state, rep):
            nonlocal since
            S, dom = self.system, self.domain
            h, A = state.u[: S.n], state.u[S.n:]
            mass = S.total_mass(state.u)
            # Net discharge Q, integrated by the same BDF2 formula as the mass, so that
            # mass - mass0 - Q is the accumulated Newton residual of the balance, not a quadrature error.
            flux_in, flux_out = S.boundary_fluxes(state.u)
            a0, a1, a2 = bdf_coefficients(state.times)
            discharge[:] = [discharge[1], (rep.dt * (flux_in - flux_out) - a1 * discharge[1] - a2 * discharge[0]) / a0]
            xm, xr = tracker.summary(A)
            measured, x0 = edge.observe(h[dom.dof], A[dom.dof], self.initial.h0)
            front_t.append(state.t)
            front_x0.append(x0)
            row = dict(**measured, step=state.steps, t=state.t, dt=rep.dt, mass=mass, mass_drift=mass / mass0 - 1.0,
                       flux_in=flux_in, flux_out=flux_out, mass_balance=(mass - mass0 - discharge[1]) / mass0,
                       h_min=float(h.min()), h_max=float(h.max()), A_max=float(A.max()), A_min_raw=rep.A_min_raw,
                       centroid_x_mean=xm, centroid_x_rms=xr, newton_iterations=rep.newton_iterations,
                       krylov_iterations=rep.krylov_iterations, residual=rep.residuals[-1],
                       error_estimate=rep.error, rejected=rep.rejected, nodes=dom.mesh.p.shape[1],
                       wall_seconds=wall_before + time.perf_counter() - wall0)
            log.append(row)
            latest[0] = state
            if progress is not None:
                progress(row, self.cfg.time.t_end)
            since += 1
            check_stop()  # a signal during the step stops here, with the log and latest state agreeing
            return self.adapter is not None and self.adapter.due(dom, state.u, since)

        def adapt(state):
            nonlocal tracker, edge, since
            state, row = self._adapt(state)
            previous = tracker.previous, edge.previous
            tracker, edge = self.front_tracker(), self.front_analysis()
            tracker.previous, edge.previous = previous
            writer.use(self.domain)
            since = 0
            adaptations.append(row)
            write_csv(os.path.join(out_dir, ADAPTATIONS), adaptations, ADAPT_COLUMNS)
            return state

        with cooperative_stop():  # a stop lands after a step (check_stop), not inside one
            try:
                check_stop()  # one noted before this run began (the previous run of a sweep)
                for k, t_out in self.output_times(next_out):
                    while t_out > state.t + 1e-12 * max(1.0, t_out):
                        state = self.stepper.advance(state, t_out, on_step)
                        if t_out > state.t + 1e-12 * max(1.0, t_out):  # paused: the mesh is due
                            state = adapt(state)
                    if k == 0 or writer.entries[-1][0] < state.t - 1e-12 * max(1.0, state.t):
                        writer.write(state.t, state.u, self.point_fields)
                    checkpoint(state)
            except (TimeStepError, AdaptError, KeyboardInterrupt, OSError, SystemError) as exc:
                if isinstance(exc, SystemError) and not interrupted(exc):
                    raise
                state = latest[0]
                if self.adapter is not None and state.u.shape != (2 * self.system.n,):
                    raise RunError(f"{exc}: the adaptation failed, after the last checkpoint in {out_dir};"
                                   " continue from it with --restart") from exc
                try:
                    checkpoint(state)  # steps after the last output are kept: a restart continues from here
                    writer.write_single(stale, state.u, self.point_fields)
                except OSError as again:  # a full disk: the last checkpoint written stays whole (atomic writes)
                    raise RunError(f"{exc}; saving the state failed too ({again}): the last complete checkpoint in"
                                   f" {out_dir} is kept; free space and continue with --restart") from exc
                finally:
                    log.close()
                self.state = state
                why = "interrupted" if interrupted(exc) else str(exc)
                detail = getattr(self.stepper, "last_failure", "")
                raise RunError(f"{why}{'; last Newton failure: ' + detail if detail else ''}."
                               f" The last accepted state (t = {state.t:.6g}, step {state.steps}) is saved in"
                               f" {out_dir} ({CHECKPOINT}; fields in {STOPPED}); continue with --restart") from exc
        log.close()
        self.state = state
        return self.summary(out_dir, state, mass0)

    def summary(self, out_dir: str, state: State, mass0: float) -> dict:
        S = self.system
        d = read_diagnostics(os.path.join(out_dir, DIAGNOSTICS))
        h, A = state.u[: S.n], state.u[S.n:]
        speed = fit_slope(d["t"], d["centroid_x_mean"]) if len(d["t"]) > 2 else float("nan")
        return dict(t=state.t, steps=state.steps, rejected=state.rejected,
                    mass_drift=S.total_mass(state.u) / mass0 - 1.0, h_min=float(h.min()),
                    h_max=float(h.max()), A_max=float(A.max()),
                    A_min_raw=float(np.min(d["A_min_raw"])) if len(d["t"]) else 0.0,
                    front_speed=speed,
                    newton_per_step=float(np.mean(d["newton_iterations"])) if len(d["t"]) else 0.0,
                    krylov_per_step=float(np.mean(d["krylov_iterations"])) if len(d["t"]) else 0.0,
                    wall_seconds=float(d["wall_seconds"][-1]) if len(d["t"]) else 0.0,
                    mesh=self.domain.describe(), out_dir=out_dir, **self._adaptations(out_dir))

    def _adaptations(self, out_dir: str) -> dict:
        """For an adaptive run: how many meshes were made, and the largest transfer error."""
        path = os.path.join(out_dir, ADAPTATIONS)
        if self.adapter is None or not os.path.exists(path):
            return {}
        with open(path) as f:
            errors = [float(r["transfer_error"]) for r in csv.DictReader(f)]
        return dict(adaptations=len(errors), transfer_error_max=max(errors, default=0.0))
