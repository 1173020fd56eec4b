"""A run, set up from a config: config -> mesh -> model -> stepper -> output.

``Simulation(cfg).run(out_dir)`` writes ``fields.pvd`` + ``fields_*.vtu`` every
``output.interval``, a ``diagnostics.csv`` row per accepted step, the resolved ``config.toml``
and a ``checkpoint.npz`` at every output; ``run(out_dir, restart=True)`` continues from it.
The loop is ``loop.TimeLoop`` with the observers of ``observers``. If the run stops (the time
step collapses, a signal, a full disk), the last accepted state is written out and checkpointed
before ``RunError`` is raised, so nothing computed is lost.
"""
from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass

import numpy as np

from .. import ranks
from ..config import fields as fields_mod
from ..config import loader as config_mod
from ..config.loader import Config
from ..errors import ArgumentError, InputError, Named, SolveError, cooperative_stop, interrupted
from ..files import ADAPTATIONS, CHECKPOINT, CONFIG, DIAGNOSTICS, FRONT, RUN_FILES, STOPPED, atomic_text, prepare_out
from ..meshing import domain as mesh_mod
from ..meshing.adapt import Adapter, AdaptError, base_domain
from ..meshing.domain import Domain
from ..progress import report, warn
from ..solver import backend
from ..solver.assembly import P1System
from ..solver.timestep import BDF2, State, TimeStepError
from .adaptive import AdaptiveMesh, Discretization
from .analysis import FrontAnalysis, FrontTracker, front_analysis_of
from .loop import TimeLoop, output_times
from .observers import Adaptations, Checkpoints, Diagnostics, FrontRecord, Series
from .output import count_rows, load_checkpoint, load_front, read_diagnostics, run_lock


class RunError(Named, SolveError):
    """The run stopped; its last state is saved (the message says where, and names ``restart``)."""


@dataclass(frozen=True)
class RunSummary:
    """What a run did: the final time and state's extrema, the mass drift (closed domains: round-off),
    the front speed (slope of the mean A-centroid), the solver's work, and, on an adaptive mesh, the
    adaptations and the largest transfer error (in tolerances)."""
    t: float
    steps: int
    rejected: int
    mass_drift: float
    h_min: float
    h_max: float
    A_max: float
    A_min_raw: float
    front_speed: float
    newton_per_step: float
    krylov_per_step: float
    wall_seconds: float
    mesh: str
    out_dir: str
    adaptations: int | None = None
    transfer_error_max: float | None = None


@dataclass
class _Records:
    """A run's observers by name (the loop holds them in the order they are called)."""
    front: FrontRecord
    diagnostics: Diagnostics
    series: Series
    adaptations: Adaptations | None
    checkpoints: Checkpoints


@dataclass
class Restart:
    """A checkpoint, checked against the run it continues: its arrays, the state, the series' frames."""
    checkpoint: dict
    state: State
    entries: list
    front: dict | None = None  # front.npz, read and checked with the rest


class Simulation:
    """A run: ``Simulation(cfg).run(out_dir)``; afterwards ``state`` holds the final state.

    ``cfg``: a ``Config`` (or a path to a TOML file). The mesh, the fields and the initial state
    are built and checked here, before any file is touched. ``h`` and ``A`` give the current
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
        self.front_dx = cfg.adapt.dx_min if cfg.adapt.enabled else float(np.median(np.sqrt(2.0 * self.system.area)))

    def _build(self, domain: Domain) -> Discretization:
        """Mesh-dependent parts: fields, system, stepper (and this Simulation's view of them)."""
        cfg = self.cfg
        self.domain = domain
        self.fields = fields_mod.evaluate(cfg.fields.expressions(), domain.dof_coords)
        self.point_fields = {k: v[domain.dof] for k, v in self.fields.items()}  # written with h and A
        self.system = S = P1System.of(domain, self.params, cfg.scheme, fields=self.fields,
                                      partition=backend.partition(cfg.solver, domain))
        self.stepper = BDF2(S, cfg.time, cfg.solver, u_dirichlet=self.inflow_values, scheme=cfg.scheme)
        self.disc = Discretization(domain, S, self.stepper)
        return self.disc

    def adaptive_mesh(self) -> AdaptiveMesh | None:
        """The run's adapt + transfer + rebuild component (None on a fixed mesh)."""
        if self.adapter is None:
            return None
        t = self.cfg.time
        return AdaptiveMesh(self.adapter, self._build, self.inflow_values, self.cfg.adapt.transfer_tol, t.atol, t.rtol)

    @property
    def inflow_values(self) -> tuple[float, float]:
        """(h, A) held at inflow nodes: boundary.h_in (default: the layer's h0) and A = 0."""
        return self.cfg.boundary.h_in or self.initial.h0, 0.0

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

    def front_analysis(self, disc: Discretization | None = None) -> FrontAnalysis:
        """The leading-edge analysis on this mesh (on an adaptive one: lines and spacing of the base)."""
        return front_analysis_of((disc or self.disc).domain, self.cfg.analysis, self.initial.h0, self.adapter)

    def front_tracker(self, disc: Discretization | None = None) -> FrontTracker:
        disc = disc or self.disc
        strips = FrontTracker.default_strips(self.adapter.base) if self.adapter else None
        return FrontTracker(disc.domain, disc.system.mass, strips)

    def output_times(self, start_index: int):
        """(k, t_k = k interval) from start_index on, below t_end, then (k, t_end)."""
        return output_times(self.cfg.output.interval, self.cfg.time.t_end, start_index)

    def _next_output(self, t: float, entries: list) -> int:
        """The first output index due after a checkpoint at t (the interval may have changed)."""
        dt, eps = self.cfg.output.interval, 1e-9 * max(1.0, t)
        k = max(0, math.ceil((t - eps) / dt))
        if entries and entries[-1][0] >= min(k * dt, self.cfg.time.t_end) - eps:
            k += 1
        return k

    def restore(self, out_dir: str) -> Restart:
        """The checkpoint in out_dir, checked against this config, this mesh and the files it refers to."""
        saved = os.path.join(out_dir, CONFIG)
        if not os.path.isfile(saved):
            raise ArgumentError("{restart}: no {name} in {v}", "restart", name=CONFIG, v=out_dir)
        diff = config_mod.load_saved(saved).restart_differences(self.cfg)
        if diff:
            raise InputError("the restart's config changes the run: " + "; ".join(diff))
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
        # the front's and the adaptations' history is written with every checkpoint: a missing
        # file would be lost silently (checkpoints without a "front" entry predate front.npz)
        needed = ([FRONT] if "front" in ck else []) + ([ADAPTATIONS] if self.adapter is not None else [])
        for name in needed:
            if not os.path.isfile(os.path.join(out_dir, name)):
                raise InputError(f"{os.path.join(out_dir, name)}: missing, but the checkpointed run wrote it;"
                                 " restore it or start a new run")
        front = load_front(out_dir) if os.path.exists(os.path.join(out_dir, FRONT)) else None
        return Restart(ck, state, entries, front)

    def run(self, out_dir: str, restart: bool = False, overwrite: bool = False) -> RunSummary:
        """Run to time.t_end into out_dir, which must be empty or new; ``restart``: continue the run
        in out_dir from its checkpoint; ``overwrite``: replace the results of a run there (only the
        files a run writes are removed, once this run's input is checked). The directory is locked
        meanwhile. Progress: ``step`` and ``adapt`` events (``progress``)."""
        if not out_dir:
            raise ArgumentError("{out_dir} must name a directory", "out_dir")
        if os.path.exists(out_dir) and not os.path.isdir(out_dir):
            raise ArgumentError("{out_dir} {v} exists and is not a directory", "out_dir", v=out_dir)
        # under MPI rank 0 checks out_dir for all ranks (ranks.on_root): the others could see what it
        # has begun to write and stop alone, leaving it waiting for them
        if restart:
            ranks.on_root(prepare_out, out_dir, True, False, RUN_FILES)
            resumed = self.restore(out_dir)  # checked before anything is written
        else:  # refused before the lock file is made: a refused directory is left as it was
            ranks.on_root(prepare_out, out_dir, False, overwrite, RUN_FILES, series=True, remove=False)
        ranks.barrier()  # every MPI rank has read its restart before rank 0 writes to out_dir
        ranks.on_root(os.makedirs, out_dir, exist_ok=True)
        with run_lock(out_dir):
            if not restart:
                ranks.on_root(prepare_out, out_dir, False, overwrite, RUN_FILES, series=True)
            report("run", f"mesh: {self.domain.describe()}", out_dir=out_dir, restart=restart)
            report("run", f"scheme: {self.cfg.scheme.describe()}")
            self.cfg.scheme.warn_if_coarse(self.front_dx)
            return self._run(out_dir, resumed if restart else None)

    def _records(self, out_dir: str, resumed: Restart | None):
        """The state to start from, the loop with its observers (and them by name), and the output
        index due first."""
        disc, mesh = self.disc, self.adaptive_mesh()
        front = FrontRecord(self.front_tracker, self.front_analysis, disc, self.initial.h0)
        if resumed is not None:
            ck, state = resumed.checkpoint, resumed.state
            front.resume(ck, resumed.front, state.t)
            d = read_diagnostics(os.path.join(out_dir, DIAGNOSTICS))
            diag = Diagnostics(out_dir, front, float(ck["mass0"]), self.cfg.time.t_end, float(ck["wall"]),
                               list(ck["discharge"]) if "discharge" in ck else [0.0, 0.0],  # older ones lack it
                               keep_rows=state.steps, history={k: v[: state.steps] for k, v in d.items()})
            series = Series(out_dir, disc, lambda: self.point_fields, resumed.entries)
            if mesh is not None:
                mesh.since = int(ck["adapt_since"]) if "adapt_since" in ck else 0
                mesh.pending = bool(ck["adapt_pending"]) if "adapt_pending" in ck else False
            disc.stepper.linear.restore_kept(ck, self.system.n)  # a stop's checkpoint: the kept preconditioners
            start = self._next_output(state.t, resumed.entries)
        else:
            state = self.stepper.initial_state(self.u0)
            diag = Diagnostics(out_dir, front, self.system.total_mass(state.u), self.cfg.time.t_end)
            front.begin(disc, state)
            series, start = Series(out_dir, disc, lambda: self.point_fields), 0
        adaptations = None
        if mesh is not None:
            adaptations = Adaptations(out_dir, self._old_adaptations(out_dir, state) if resumed else None)
        rec = _Records(front, diag, series, adaptations, Checkpoints(out_dir, front, [front, diag, series], mesh))
        observers = [o for o in (front, diag, series, adaptations, rec.checkpoints) if o is not None]
        return state, TimeLoop(disc, observers, mesh), start, rec

    @staticmethod
    def _old_adaptations(out_dir: str, state: State) -> list[dict]:
        path = os.path.join(out_dir, ADAPTATIONS)
        if not os.path.exists(path):
            return []
        with open(path) as f:
            return [r for r in csv.DictReader(f) if int(r["step"]) <= state.steps]

    def _run(self, out_dir: str, resumed: Restart | None) -> RunSummary:
        state, loop, start, rec = self._records(out_dir, resumed)
        atomic_text(os.path.join(out_dir, CONFIG), self.cfg.to_toml())
        stale = os.path.join(out_dir, STOPPED)
        if os.path.exists(stale) and ranks.is_root():
            os.unlink(stale)
        with cooperative_stop():  # a stop lands after a step (check_stop), not inside one
            try:
                state = loop.run(state, self.output_times(start))
            except (TimeStepError, AdaptError, KeyboardInterrupt, OSError, SystemError) as exc:
                if isinstance(exc, SystemError) and not interrupted(exc):
                    raise
                self._save_stopped(exc, loop, rec, out_dir)
        rec.diagnostics.close()
        self.state = state
        return self._summary(out_dir, state, rec, loop)

    def _save_stopped(self, exc: BaseException, loop: TimeLoop, rec: _Records, out_dir: str):
        """Keep the steps after the last output (a restart continues from there), then raise RunError."""
        state = loop.latest
        if self.adapter is not None and state.u.shape != (2 * self.system.n,):
            raise RunError("{exc}: the adaptation failed, after the last checkpoint in {out_dir}; continue from it"
                           " with {restart}", "restart", exc=str(exc), out_dir=out_dir) from exc
        try:
            rec.checkpoints.save(loop, state, stop=True)
            rec.series.writer.write_single(os.path.join(out_dir, STOPPED), state.u, self.point_fields)
        except OSError as again:  # a full disk: the last checkpoint written stays whole (atomic writes)
            raise RunError("{exc}; saving the state failed too ({again}): the last complete checkpoint in"
                           " {out_dir} is kept; free space and continue with {restart}", "restart", exc=str(exc),
                           again=str(again), out_dir=out_dir) from exc
        finally:
            rec.diagnostics.close()
        self.state = state
        why = "interrupted" if interrupted(exc) else str(exc)
        detail = getattr(self.stepper, "last_failure", "")
        err = RunError("{why}. The last accepted state (t = {t:.6g}, step {steps}) is saved in {out_dir}"
                       " ({checkpoint}; fields in {stopped}); continue with {restart}", "restart",
                       why=why + (f"; last Newton failure: {detail}" if detail else ""), t=state.t, steps=state.steps,
                       out_dir=out_dir, checkpoint=CHECKPOINT, stopped=STOPPED)
        raise err from exc

    def _summary(self, out_dir: str, state: State, rec: _Records, loop: TimeLoop) -> RunSummary:
        S, diag = self.system, rec.diagnostics
        h, A = state.u[: S.n], state.u[S.n:]
        adapted = rec.adaptations.summary() if rec.adaptations is not None else {}
        tol = self.cfg.adapt.transfer_tol
        if adapted and tol and adapted["transfer_error_max"] > tol:
            warn("adapt", f"a new mesh changed the fields by {adapted['transfer_error_max']:.2g} tolerances, more"
                          f" than adapt.transfer_tol = {tol:g} allows, after {loop.mesh.keep_passes} remakes of the"
                          f" mesh (see {ADAPTATIONS}); lower adapt.dx_max")
        return RunSummary(t=state.t, steps=state.steps, rejected=state.rejected,
                          mass_drift=S.total_mass(state.u) / diag.mass0 - 1.0, h_min=float(h.min()),
                          h_max=float(h.max()), A_max=float(A.max()), mesh=self.domain.describe(), out_dir=out_dir,
                          **diag.summary(), **adapted)
