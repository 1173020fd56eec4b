"""The observers of a 2D run (``loop.Observer``), each one record of it:

* ``FrontRecord``: the front after every step, as centroids per strip (``FrontTracker``) and as
  the leading edge x0(y) (``FrontAnalysis``), and the x0(y) series of front.npz;
* ``Diagnostics``: a diagnostics.csv row per step (mass, the discharge balance, extrema, the
  front, the solver's iterations), a ``step`` progress event, and the run's summary numbers;
* ``Series``: the VTU files and fields.pvd index at the output times;
* ``Adaptations``: adaptations.csv and an ``adapt`` progress event per new mesh;
* ``Checkpoints``: checkpoint.npz (and front.npz) at the output times, from every part's
  ``save()``.

Each is built with what it needs and calls nothing back; a record that reads another's (the
diagnostics read the front's columns of the same step) says so in ``follows``, which ``TimeLoop``
checks. A record that a checkpoint keeps has ``save()`` (its arrays) and ``restore(ck, state)``,
which reads and checks what the run directory holds of it and writes nothing: writing starts at
``begin``, once every part of the restart has been checked.
"""
from __future__ import annotations

import csv
import os
import time

import numpy as np

from ..config.settings import AnalysisSettings
from ..errors import InputError
from ..files import ADAPTATIONS, DIAGNOSTICS, FRONT, write_csv
from ..meshing.adapt import Adapter
from ..progress import report
from ..solver.timestep import State, bdf_coefficients
from . import checkpoint
from .adaptive import ADAPT_COLUMNS, Discretization
from .analysis import FrontTracker, fit_slope, front_analysis_of
from .loop import Observer
from .output import DiagnosticsLog, SeriesWriter, count_rows, load_front, read_diagnostics, save_front
from .sampling import PieceSampler

COLUMNS = ["step", "t", "dt", "mass", "mass_drift", "flux_in", "flux_out", "mass_balance",
           "h_min", "h_max", "A_max", "A_min_raw",
           "centroid_x_mean", "centroid_x_rms", "x0_mean", "x0_rms", "x0_q_dominant", "fingers", "m_mean", "m_rms",
           "newton_iterations", "krylov_iterations", "residual",
           "error_estimate", "rejected", "nodes", "wall_seconds"]
HISTORY = ("t", "centroid_x_mean", "A_min_raw", "newton_iterations", "krylov_iterations", "wall_seconds")


def summary_numbers(d: dict) -> dict:
    """What a run's summary says of its diagnostics columns ``d`` (``HISTORY``): the front speed
    (slope of the mean centroid), the smallest A before clipping, the mean iterations, the wall time."""
    n = len(d["t"])
    return dict(front_speed=fit_slope(d["t"], d["centroid_x_mean"]) if n > 2 else float("nan"),
                A_min_raw=float(np.min(d["A_min_raw"])) if n else 0.0,
                newton_per_step=float(np.mean(d["newton_iterations"])) if n else 0.0,
                krylov_per_step=float(np.mean(d["krylov_iterations"])) if n else 0.0,
                wall_seconds=float(d["wall_seconds"][-1]) if n else 0.0)


def _require_file(out_dir: str, name: str) -> str:
    path = os.path.join(out_dir, name)
    if not os.path.isfile(path):
        raise InputError(f"{path}: missing, but the checkpointed run wrote it; restore it or start a new run")
    return path


class FrontRecord(Observer):
    """The front after every step; ``columns`` holds the last step's diagnostics of it.
    ``analysis``: the [analysis] section; ``adapter``: an adaptive run's, whose base mesh sets
    the strips and lines on every mesh; ``front``: a distributed mesh's (strips, FrontAnalysis),
    made on the whole mesh, its sampling by rows."""

    def __init__(self, out_dir: str, disc: Discretization, analysis: AnalysisSettings, h0: float,
                 adapter: Adapter | None = None, front: tuple | None = None):
        self.out_dir, self.analysis, self.h0, self.adapter, self.front = out_dir, analysis, h0, adapter, front
        self._sampler: PieceSampler | None = None
        self._on(disc)
        self.t: list[float] = []
        self.x0: list[np.ndarray] = []
        self.columns: dict[str, float] = {}
        self.restored = False

    def _on(self, disc: Discretization) -> None:
        if self.front is not None:
            S = disc.system
            mass = S.mass.copy()
            mass[S.space.owned:] = 0.0  # each dof counted by its owner
            self.tracker = FrontTracker(disc.domain, mass, self.front[0], S.space)
            self.edge = self.front[1]
            return
        strips = FrontTracker.default_strips(self.adapter.base) if self.adapter is not None else None
        S = disc.system
        if S.space.distributed:  # a distributed adapted mesh: each dof counted by its owner
            mass = S.mass.copy()
            mass[S.space.owned:] = 0.0
            assert self.adapter is not None  # a distributed mesh without a front given is adaptive
            if self._sampler is None:
                self._sampler = PieceSampler(self.adapter.base)
            self.tracker = FrontTracker(disc.domain, mass, strips, S.space)
            self.edge = front_analysis_of(disc.domain, self.analysis, self.h0, self.adapter, sampler=self._sampler)
            return
        self.tracker = FrontTracker(disc.domain, S.mass, strips)
        self.edge = front_analysis_of(disc.domain, self.analysis, self.h0, self.adapter)

    def begin(self, loop, state) -> None:
        if self.restored:
            return
        S, dom = loop.disc.system, loop.disc.domain
        self.tracker.summary(state.u[S.n:])
        self.t, self.x0 = [state.t], [self.edge.positions(state.u[: S.n][dom.dof], state.u[S.n:][dom.dof])]

    def restore(self, ck: dict, state: State) -> None:
        """The trackers' last fronts from the checkpoint, front.npz's series up to its time."""
        _require_file(self.out_dir, FRONT)
        front = load_front(self.out_dir)
        self.tracker.previous = ck["front"] if ck["front"].size else None
        self.edge.previous = ck["edge"] if ck["edge"].size else None
        keep = front["t"] <= state.t * (1 + 1e-12)
        self.t, self.x0, self.restored = list(front["t"][keep]), list(front["x0"][keep]), True

    def step(self, loop, state, rep):
        S, dom = loop.disc.system, loop.disc.domain
        h, A = state.u[: S.n], state.u[S.n:]
        xm, xr = self.tracker.summary(A)
        measured, x0 = self.edge.observe(h[dom.dof], A[dom.dof], self.h0)
        self.t.append(state.t)
        self.x0.append(x0)
        self.columns = dict(measured, centroid_x_mean=xm, centroid_x_rms=xr)

    def remeshed(self, loop, adaptation):
        previous = self.tracker.previous, self.edge.previous
        self._on(loop.disc)
        self.tracker.previous, self.edge.previous = previous

    def save(self) -> dict:
        """front.npz, written now, and the checkpoint's arrays: the trackers' last fronts."""
        save_front(self.out_dir, self.t, self.edge.y, self.x0)
        none = np.zeros(0)
        return dict(front=self.tracker.previous if self.tracker.previous is not None else none,
                    edge=self.edge.previous if self.edge.previous is not None else none)


class Diagnostics(Observer):
    """A diagnostics.csv row per step. The net discharge Q is integrated by the same BDF2 formula
    as the mass, so that mass - mass0 - Q is the accumulated Newton residual of the balance, not a
    quadrature error. ``history``: the columns ``HISTORY`` of every row, a restart's earlier ones
    included."""
    follows = (FrontRecord,)

    def __init__(self, out_dir: str, front: FrontRecord, t_end: float):
        self.path, self.front, self.t_end = os.path.join(out_dir, DIAGNOSTICS), front, t_end
        self.mass0: float | None = None  # set by begin (a new run) or restore
        self.discharge, self.wall_before, self.wall0 = [0.0, 0.0], 0.0, time.perf_counter()
        self.keep_rows: int | None = None
        self.history: dict[str, list[float]] = {k: [] for k in HISTORY}
        self.log: DiagnosticsLog | None = None

    def begin(self, loop, state) -> None:
        if self.mass0 is None:  # a new run
            self.mass0 = loop.disc.system.total_mass(state.u)
        self.wall0 = time.perf_counter()
        self.log = DiagnosticsLog(self.path, COLUMNS, keep_rows=self.keep_rows)

    def restore(self, ck: dict, state: State) -> None:
        """The balance's terms and the wall time from the checkpoint, the rows up to its step."""
        rows = count_rows(self.path)
        if rows < state.steps:
            raise InputError(f"{self.path} has {rows} rows, the checkpoint {state.steps} steps: restore it or start"
                             " a new run")
        d = read_diagnostics(self.path)
        self.history = {k: list(d[k][: state.steps]) for k in HISTORY}
        self.mass0, self.discharge, self.wall_before = float(ck["mass0"]), list(ck["discharge"]), float(ck["wall"])
        self.keep_rows = state.steps

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.wall0

    def step(self, loop, state, rep):
        S, dom = loop.disc.system, loop.disc.domain
        h, A, V = state.u[: S.n], state.u[S.n:], S.space
        mass, mass0, q = S.total_mass(state.u), self.mass0, self.discharge
        flux_in, flux_out = loop.disc.stepper.boundary_fluxes(state, rep)
        a0, a1, a2 = bdf_coefficients(state.times)
        q[:] = [q[1], (rep.dt * (flux_in - flux_out) - a1 * q[1] - a2 * q[0]) / a0]
        row = dict(**self.front.columns, step=state.steps, t=state.t, dt=rep.dt, mass=mass,
                   mass_drift=mass / mass0 - 1.0, flux_in=flux_in, flux_out=flux_out,
                   mass_balance=(mass - mass0 - q[1]) / mass0, h_min=V.min(V.own(h)), h_max=V.max(V.own(h)),
                   A_max=V.max(V.own(A)), A_min_raw=rep.A_min_raw, newton_iterations=rep.newton_iterations,
                   krylov_iterations=rep.krylov_iterations, residual=rep.residuals[-1], error_estimate=rep.error,
                   rejected=rep.rejected, nodes=dom.nodes, wall_seconds=self.wall())
        self.log.append(row)
        for k in HISTORY:
            self.history[k].append(row[k])
        report("step", f"t = {state.t:.6g}, dt = {rep.dt:.3g}, step {state.steps}, Newton {rep.newton_iterations},"
                       f" Krylov {rep.krylov_iterations}, mass drift {row['mass_drift']:+.1e}, {row['nodes']} nodes",
               row=row, t_end=self.t_end)

    def close(self) -> None:
        if self.log is not None:
            self.log.close()

    def summary(self) -> dict:
        return summary_numbers({k: np.array(v, float) for k, v in self.history.items()})

    def save(self) -> dict:
        """The checkpoint's arrays: the first mass, the discharge's last two sums, the wall time."""
        return dict(mass0=self.mass0, discharge=np.array(self.discharge), wall=self.wall())


class Series(Observer):
    """The VTU series: a frame at every output time not written yet, with the mesh's
    ``point_fields`` beside h and A."""

    def __init__(self, out_dir: str, disc: Discretization):
        self.out_dir, self.writer = out_dir, SeriesWriter(out_dir, disc.domain)

    def restore(self, ck: dict, state: State) -> None:
        """The frames written before the checkpoint (each must still be there)."""
        entries = list(zip(ck["entry_t"].tolist(), ck["entry_file"].tolist()))
        for _, name in entries:
            if not os.path.isfile(os.path.join(self.out_dir, name)):
                raise InputError(f"{os.path.join(self.out_dir, name)}: missing, but fields.pvd of the checkpointed run"
                                 " lists it; restore it or start a new run")
        self.writer.entries = entries

    def output(self, loop, k, state):
        entries = self.writer.entries
        if k == 0 or entries[-1][0] < state.t - 1e-12 * max(1.0, state.t):
            self.writer.write(state.t, state.u, loop.disc.point_fields)

    def remeshed(self, loop, adaptation):
        self.writer.use(loop.disc.domain)

    def save(self) -> dict:
        """The checkpoint's arrays: the frames' times and files."""
        return dict(entry_t=np.array([e[0] for e in self.writer.entries]),
                    entry_file=np.array([e[1] for e in self.writer.entries]))


class Adaptations(Observer):
    """adaptations.csv: one row per new mesh (``rows``: every row of the run, restarts included)."""

    def __init__(self, out_dir: str):
        self.path, self.restored = os.path.join(out_dir, ADAPTATIONS), False
        self.rows: list[dict] = []

    def restore(self, ck: dict, state: State) -> None:
        """The rows of the adaptations up to the checkpoint's step."""
        with open(_require_file(os.path.dirname(self.path), ADAPTATIONS)) as f:
            self.rows = [r for r in csv.DictReader(f) if int(r["step"]) <= state.steps]
        self.restored = True

    def begin(self, loop, state) -> None:
        if not self.restored:  # a new run: no rows from an earlier one
            write_csv(self.path, self.rows, ADAPT_COLUMNS)

    def remeshed(self, loop, adaptation):
        self.rows.append(adaptation.row())
        write_csv(self.path, self.rows, ADAPT_COLUMNS)
        report("adapt", f"t = {adaptation.t:.6g}: new mesh, {adaptation.nodes_before} -> {adaptation.nodes} nodes"
                        f" (transfer error {adaptation.transfer_error:.2g} tolerances)", row=adaptation.row())

    def summary(self) -> dict:
        errors = [float(r["transfer_error"]) for r in self.rows]
        return dict(adaptations=len(errors), transfer_error_max=max(errors, default=0.0))


class Checkpoints(Observer):
    """checkpoint.npz at every output time: the state (with its BDF2 history), the linear
    solver's, and ``parts``' ``save()`` (the front, the diagnostics' balance, the series' index,
    the adaptive mesh), in the format of ``checkpoint``."""
    follows = (FrontRecord, Diagnostics, Series, Adaptations)

    def __init__(self, out_dir: str, parts: list):
        self.out_dir, self.parts = out_dir, parts

    def output(self, loop, k, state):
        self.save(loop, state)

    def save(self, loop, state, stop: bool = False) -> None:
        """``stop``: the run ends here (a signal, a failure), so the linear solver's kept
        preconditioners are saved with the state, not rebuilt: a restart then repeats the run that
        was not stopped, which kept them (at an output time both runs build them anew)."""
        arrays = dict(state.save(), **loop.disc.stepper.linear.save(stop))
        for part in self.parts:
            arrays.update(part.save())
        space = loop.disc.system.space
        checkpoint.write(self.out_dir, arrays, stopped=stop, part=space if space.distributed else None)
