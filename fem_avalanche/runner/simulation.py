"""A run, built from a config: config -> mesh -> model -> stepper -> records.

``Simulation(cfg)`` builds the mesh (adapted to the initial state on an adaptive run), the
discretization and the initial state, and checks them, before any file is touched.
``run(out_dir)`` carries it out (``execution``): ``fields.pvd`` + ``fields_*.vtu`` every
``output.interval``, a ``diagnostics.csv`` row per accepted step, the resolved ``config.toml``
and a ``checkpoint.npz`` (``checkpoint``) at every output; ``run(out_dir, restart=True)``
continues from it.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .. import ranks
from ..config import fields as fields_mod
from ..config import loader as config_mod
from ..config.loader import Config
from ..errors import ArgumentError, InputError
from ..files import CONFIG
from ..meshing import domain as mesh_mod
from ..meshing.adapt import Adapter, base_domain
from ..meshing.domain import Domain
from ..meshing.geometry import areas
from ..solver import backend
from ..solver.adapted import Pieces
from ..solver.assembly import P1System
from ..solver.distributed import distribute
from ..solver.petsc import petsc
from ..solver.timestep import BDF2, State
from . import checkpoint
from .adaptive import AdaptiveMesh, Discretization
from .analysis import FrontTracker, front_analysis_of
from .execution import RunError, RunSummary, execute  # noqa: F401  (RunError: raised by run)
from .observers import Adaptations, Checkpoints, Diagnostics, FrontRecord, Series


@dataclass
class Records:
    """A run's observers, in the order the loop calls them (``observers``)."""
    front: FrontRecord
    diagnostics: Diagnostics
    series: Series
    adaptations: Adaptations | None
    checkpoints: Checkpoints

    def observers(self) -> list:
        return [o for o in (self.front, self.diagnostics, self.series, self.adaptations, self.checkpoints) if o]

    def restore(self, ck: dict, state: State) -> None:
        """Each record's part of a checkpoint (read and checked; nothing is written)."""
        for part in (self.front, self.diagnostics, self.series, self.adaptations):
            if part is not None:
                part.restore(ck, state)


@dataclass
class Start:
    """Where a run begins: the state, its records, the adaptive mesh (or None), and the index of
    the first output due."""
    state: State
    records: Records
    mesh: AdaptiveMesh | None
    first_output: int


def initial_fields(ini, dom: Domain) -> np.ndarray:
    """u0 of [initial] (``ini``) on ``dom``, refused if the stripe lies off the mesh or is too
    narrow for it."""
    x0, x1, _, _ = dom.bbox
    if not 0.0 <= ini.x_center <= x1 - x0:
        raise InputError(f"initial.x_center = {ini.x_center:g} lies outside the mesh (0 to {x1 - x0:g}"
                         " from its left end)")
    u0 = ini(dom)
    part = getattr(dom, "part", None)  # a distributed mesh's: the largest A over the ranks
    A_max = part.max(u0[dom.ndof:]) if part is not None else float(u0[dom.ndof:].max()) if dom.ndof else 0.0
    if ini.A0 > 0 and A_max < 0.5 * ini.A0 * (1 - ini.noise):
        raise InputError(f"the mesh ({dom.describe().split(':')[0]}) does not resolve the initial stripe"
                         f" (initial.width = {ini.width:g}): its largest nodal A is {A_max:.3g} of A0 ="
                         f" {ini.A0:g}; refine mesh.dx")
    return u0


def checked_field(values, n: int, name: str) -> np.ndarray:
    """``values`` as n finite numbers, > 0 for h, >= 0 for A (an ArgumentError naming ``name``)."""
    try:
        v = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        v = np.full(0, np.nan)  # not numbers: refused below
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v <= 0 if name == "h" else v < 0):
        raise ArgumentError("{" + name + "} must be {n} finite values " + ("> 0" if name == "h" else ">= 0")
                            + ", one per dof, got shape {s}", name, n=n, s=v.shape)
    return v


class Simulation:
    """A run: ``Simulation(cfg).run(out_dir)``; afterwards ``state`` holds the final state.

    ``cfg``: a ``Config`` (or a path to a TOML file). ``h`` and ``A`` give the current fields on
    the dofs (before a run, the initial ones); ``domain.dof`` maps them to the mesh's nodes. With
    the petsc backend on a fixed mesh the mesh is distributed: ``domain`` is this rank's
    ``LocalDomain``, and ``h``, ``A`` and ``state`` are its local dofs' (owned first).
    ``front_dx``: the size of the cells at the front, as the mesh has them (an adaptive mesh's
    ``dx_min`` rounded to its levels).

    Parameters
    ----------
    cfg : Config or str
        The run's config, or the path of its TOML file.

    Attributes
    ----------
    state : State or None
        The final state of the last ``run`` (None before one).
    domain, system, stepper, disc
        The current mesh, its ``P1System``, its ``BDF2`` and the three together.
    front_dx : float
        The front cells' size.
    """

    def __init__(self, cfg: Config | str):
        self.cfg = cfg = config_mod.load(cfg) if isinstance(cfg, str) else cfg
        self.params, self.initial, self.adapter = cfg.parameters, cfg.initial, None
        self.front = None  # a distributed mesh's front strips and sampling, built on the whole mesh
        self.distributed = backend.distributed(cfg.solver)
        if self.distributed and not cfg.adapt.enabled:
            domain, u0, self.front_dx = self._distributed()
            self._build(domain)
            self.u0 = self.stepper.apply_dirichlet_values(u0)
        else:
            if cfg.adapt.enabled:
                self.adapter = Adapter(base_domain(cfg.mesh, cfg.adapt), cfg.adapt)
                domain = self.adapter.base
                if self.distributed:  # each rank its base cells' piece (solver.adapted)
                    backend.check_ranks(domain.ndof)
                    domain = Pieces(self.adapter, petsc().COMM_WORLD).make(())
                for _ in range(3):  # the stripe, sampled on ever better meshes
                    u = cfg.initial(domain)
                    if self.distributed:  # owners for the mesh to come (no rank refines more than its share)
                        core = self.adapter.marked(domain, u)
                        self.adapter.pieces.balance(self.adapter.zones_of(core))
                    domain = self.adapter.adapted(domain, u)
                    if self.distributed:
                        domain = self.adapter.pieces.balanced(domain, self.adapter.core_zones)
            else:
                domain = mesh_mod.from_settings(cfg.mesh)
            self._build(domain)
            self.u0 = initial_fields(cfg.initial, self.domain)
            self.front_dx = (self.adapter.dx_fine if self.adapter is not None
                             else float(np.median(np.sqrt(2.0 * self.system.area))))
        self.state: State | None = None

    def _distributed(self):
        """(this rank's piece of the mesh, its initial state, the front cells' size): rank 0 builds
        the whole mesh, the initial state and the front's sampling on it and hands out the pieces
        (``solver.distributed``); then no rank holds the whole."""
        cfg = self.cfg

        def whole():
            d = mesh_mod.from_settings(cfg.mesh)
            backend.check_ranks(d.ndof)
            u0 = initial_fields(cfg.initial, d)
            edge = front_analysis_of(d, cfg.analysis, self.initial.h0)
            dx = float(np.median(np.sqrt(2.0 * areas(d.mesh.p, d.mesh.t))))
            return d, u0, edge, FrontTracker.default_strips(d), dx
        built = ranks.root_only(whole)
        fields, samplers, shared = {}, {}, None
        if built is not None:
            d, u0, edge, strips, dx = built
            fields, samplers = {"h": u0[:d.ndof], "A": u0[d.ndof:]}, {"front": edge.sample}
            edge.sample = None  # handed out by rows
            shared = (edge, strips, dx)
        local, values, rows = distribute(built[0] if built is not None else None, fields=fields, samplers=samplers)
        del built, fields, samplers
        edge, strips, dx = local.part.mpi.bcast(shared, root=0)
        edge.sample = rows["front"]
        self.front = (strips, edge)
        return local, np.concatenate([values["h"], values["A"]]), dx

    def _build(self, domain: Domain) -> Discretization:
        """Mesh-dependent parts: fields, system, stepper (and this Simulation's view of them)."""
        cfg, self.domain = self.cfg, domain
        self.fields = fields_mod.evaluate(cfg.fields.expressions(), domain.dof_coords)
        self.system = S = P1System(domain, self.params, cfg.scheme, fields=self.fields)
        self.stepper = BDF2(S, cfg.time, cfg.solver, u_dirichlet=self.inflow_values)
        self.disc = Discretization(domain, S, self.stepper, {k: v[domain.dof] for k, v in self.fields.items()})
        return self.disc

    def adaptive_mesh(self) -> AdaptiveMesh | None:
        """The run's adapt + transfer + rebuild component (None on a fixed mesh)."""
        if self.adapter is None:
            return None
        t = self.cfg.time
        return AdaptiveMesh(self.adapter, self._build, self.inflow_values, self.cfg.adapt.transfer_tol, t.atol, t.rtol,
                            domain=self.domain)

    @property
    def inflow_values(self) -> tuple[float, float]:
        """(h, A) held at inflow nodes: boundary.h_in (default: the layer's h0) and A = 0."""
        return self.cfg.boundary.h_in or self.initial.h0, 0.0

    @property
    def h(self) -> np.ndarray:
        return self._u()[: self.system.n]

    @h.setter
    def h(self, values) -> None:
        self._set_initial(0, values, "h")

    @property
    def A(self) -> np.ndarray:
        return self._u()[self.system.n:]

    @A.setter
    def A(self, values) -> None:
        self._set_initial(1, values, "A")

    def _u(self) -> np.ndarray:
        return self.u0 if self.state is None else self.state.u  # before a run: the initial state

    def _set_initial(self, half: int, values, name: str) -> None:
        """The initial h or A on the dofs (``checked_field``), before the run (inflow values held)."""
        if self.state is not None:
            raise ArgumentError("{" + name + "}: the initial fields are set before the run, not after", name)
        u0 = self.u0.copy()
        u0[half * self.system.n:(half + 1) * self.system.n] = checked_field(values, self.system.n, name)
        self.u0 = self.stepper.apply_dirichlet_values(u0)

    def records(self, out_dir: str, mesh: AdaptiveMesh | None) -> Records:
        """The observers of a run into out_dir, each built with what it needs."""
        cfg = self.cfg
        front = FrontRecord(out_dir, self.disc, cfg.analysis, self.initial.h0, self.adapter, self.front)
        diagnostics, series = Diagnostics(out_dir, front, cfg.time.t_end), Series(out_dir, self.disc)
        parts = [front, diagnostics, series] + ([mesh] if mesh is not None else [])
        return Records(front, diagnostics, series, Adaptations(out_dir) if mesh is not None else None,
                       Checkpoints(out_dir, parts))

    def begin(self, out_dir: str) -> Start:
        """A new run into out_dir: from the initial state."""
        mesh = self.adaptive_mesh()
        return Start(self.stepper.initial_state(self.u0), self.records(out_dir, mesh), mesh, 0)

    def restore(self, out_dir: str) -> Start:
        """The checkpoint in out_dir, checked against this config, this mesh and the files it refers
        to, with every part of the run restored from it; nothing is written."""
        saved = os.path.join(out_dir, CONFIG)
        if not os.path.isfile(saved):
            raise ArgumentError("{restart}: no {name} in {v}", "restart", name=CONFIG, v=out_dir)
        diff = config_mod.load_saved(saved).restart_differences(self.cfg)
        if diff:
            raise InputError("the restart's config changes the run: " + "; ".join(diff))
        path = checkpoint.path_of(out_dir)
        mesh = self.adaptive_mesh()
        if mesh is not None and self.distributed:  # the mesh first (from checkpoint.npz), then its dofs' states
            manifest = checkpoint.manifest(out_dir)
            if "mesh_p" in manifest:
                try:
                    self._build(mesh.restore(manifest))
                except InputError as exc:
                    raise InputError(f"{path}: {exc}") from None
        part = self.system.space if self.distributed else None
        ck = checkpoint.read(out_dir, part)
        if (self.adapter is not None) != ("mesh_p" in ck):
            raise InputError(f"{path} was written {'without' if self.adapter else 'with'} an adaptive mesh,"
                             f" and adapt.enabled is {str(self.adapter is not None).lower()}: not this run's")
        if mesh is not None and not self.distributed:
            try:
                domain = mesh.restore(ck)
            except InputError as exc:
                raise InputError(f"{path}: {exc}") from None
            self._build(domain)
        state = State.restore(ck)
        if state.u.shape != (2 * self.system.n,):
            raise InputError(f"{path} has {state.u.shape[0]} unknowns, this mesh {2 * self.system.n}: not this run's")
        if not self.cfg.time.t_end > state.t * (1 + 1e-12):
            raise InputError(f"time.t_end = {self.cfg.time.t_end:g} is not after the checkpoint's"
                             f" t = {state.t:g} ({path})")
        records = self.records(out_dir, mesh)
        records.restore(ck, state)
        self.stepper.linear.restore(ck, self.system.n)  # a stop's checkpoint: the kept preconditioners
        return Start(state, records, mesh, self._next_output(state.t, records.series.writer.entries))

    def _next_output(self, t: float, entries: list) -> int:
        """The first output index due after a checkpoint at t (the interval may have changed)."""
        dt, eps = self.cfg.output.interval, 1e-9 * max(1.0, t)
        k = max(0, math.ceil((t - eps) / dt))
        if entries and entries[-1][0] >= min(k * dt, self.cfg.time.t_end) - eps:
            k += 1
        return k

    def run(self, out_dir: str, restart: bool = False, overwrite: bool = False) -> RunSummary:
        """Run to time.t_end into out_dir, which must be empty or new; ``restart``: continue the run
        in out_dir from its checkpoint; ``overwrite``: replace the results of a run there (only the
        files a run writes are removed, once this run's input is checked). The directory is locked
        meanwhile. Progress: ``step`` and ``adapt`` events (``progress``)."""
        return execute(self, out_dir, restart, overwrite)
