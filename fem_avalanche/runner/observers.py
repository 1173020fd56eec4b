"""The observers of a 2D run (``loop.Observer``), each one record of it:

* ``FrontRecord``: the front after every step, as centroids per strip (``FrontTracker``) and as
  the leading edge x0(y) (``FrontAnalysis``), and the x0(y) series of front.npz;
* ``Diagnostics``: a diagnostics.csv row per step (mass, the discharge balance, extrema, the
  front, the solver's iterations), a ``step`` progress event, and the run's summary numbers;
* ``Series``: the VTU files and fields.pvd index at the output times;
* ``Adaptations``: adaptations.csv and an ``adapt`` progress event per new mesh;
* ``Checkpoints``: checkpoint.npz (and front.npz) at the output times, from every record's
  ``arrays()``.
"""
from __future__ import annotations

import os
import time
from typing import Callable

import numpy as np

from ..files import ADAPTATIONS, DIAGNOSTICS, write_csv
from ..progress import report
from ..solver.timestep import bdf_coefficients
from .adaptive import ADAPT_COLUMNS, AdaptiveMesh, Discretization
from .analysis import FrontAnalysis, FrontTracker, fit_slope
from .loop import Observer
from .output import DiagnosticsLog, SeriesWriter, save_checkpoint, save_front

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


class FrontRecord(Observer):
    """The front after every step; ``columns`` holds the last step's diagnostics of it."""

    def __init__(self, tracker: Callable[[Discretization], FrontTracker],
                 edge: Callable[[Discretization], FrontAnalysis], disc: Discretization, h0: float):
        self._tracker, self._edge, self.h0 = tracker, edge, h0
        self.tracker, self.edge = tracker(disc), edge(disc)
        self.t, self.x0, self.columns = [], [], {}

    def begin(self, disc: Discretization, state) -> None:
        """A new run: the initial state's front."""
        S, dom = disc.system, disc.domain
        self.tracker.summary(state.u[S.n:])
        self.t, self.x0 = [state.t], [self.edge.positions(state.u[: S.n][dom.dof], state.u[S.n:][dom.dof])]

    def resume(self, ck: dict, front: dict | None, t: float) -> None:
        """A restart: the trackers' last fronts from the checkpoint, the series up to its time t."""
        self.tracker.previous = ck["front"] if ck["front"].size else None
        self.edge.previous = ck["edge"] if ck.get("edge", np.zeros(0)).size else None  # older checkpoints lack it
        if front is not None:
            keep = front["t"] <= t * (1 + 1e-12)
            self.t, self.x0 = list(front["t"][keep]), list(front["x0"][keep])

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
        self.tracker, self.edge = self._tracker(loop.disc), self._edge(loop.disc)
        self.tracker.previous, self.edge.previous = previous

    def save(self, out_dir: str) -> None:
        save_front(out_dir, self.t, self.edge.y, self.x0)

    def arrays(self) -> dict:
        none = np.zeros(0)
        return dict(front=self.tracker.previous if self.tracker.previous is not None else none,
                    edge=self.edge.previous if self.edge.previous is not None else none)


class Diagnostics(Observer):
    """A diagnostics.csv row per step. The net discharge Q is integrated by the same BDF2 formula
    as the mass, so that mass - mass0 - Q is the accumulated Newton residual of the balance, not a
    quadrature error. ``history``: the columns of the rows before a restart (``HISTORY``)."""

    def __init__(self, out_dir: str, front: FrontRecord, mass0: float, t_end: float, wall_before: float = 0.0,
                 discharge=(0.0, 0.0), keep_rows: int | None = None, history: dict | None = None):
        self.front, self.mass0, self.t_end = front, mass0, t_end
        self.discharge = list(discharge)
        self.wall0, self.wall_before = time.perf_counter(), wall_before
        self.log = DiagnosticsLog(os.path.join(out_dir, DIAGNOSTICS), COLUMNS, keep_rows=keep_rows)
        self.history = {k: list(history[k]) if history else [] for k in HISTORY}

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self.wall0

    def step(self, loop, state, rep):
        S, dom = loop.disc.system, loop.disc.domain
        h, A = state.u[: S.n], state.u[S.n:]
        mass, mass0, q = S.total_mass(state.u), self.mass0, self.discharge
        flux_in, flux_out = loop.disc.stepper.boundary_fluxes(state, rep)
        a0, a1, a2 = bdf_coefficients(state.times)
        q[:] = [q[1], (rep.dt * (flux_in - flux_out) - a1 * q[1] - a2 * q[0]) / a0]
        row = dict(**self.front.columns, step=state.steps, t=state.t, dt=rep.dt, mass=mass,
                   mass_drift=mass / mass0 - 1.0, flux_in=flux_in, flux_out=flux_out,
                   mass_balance=(mass - mass0 - q[1]) / mass0, h_min=float(h.min()), h_max=float(h.max()),
                   A_max=float(A.max()), A_min_raw=rep.A_min_raw, newton_iterations=rep.newton_iterations,
                   krylov_iterations=rep.krylov_iterations, residual=rep.residuals[-1], error_estimate=rep.error,
                   rejected=rep.rejected, nodes=dom.mesh.p.shape[1], wall_seconds=self.wall())
        self.log.append(row)
        for k in HISTORY:
            self.history[k].append(row[k])
        report("step", f"t = {state.t:.6g}, dt = {rep.dt:.3g}, step {state.steps}, Newton {rep.newton_iterations},"
                       f" Krylov {rep.krylov_iterations}, mass drift {row['mass_drift']:+.1e}, {row['nodes']} nodes",
               row=row, t_end=self.t_end)

    def close(self) -> None:
        self.log.close()

    def summary(self) -> dict:
        return summary_numbers({k: np.array(v, float) for k, v in self.history.items()})

    def arrays(self) -> dict:
        return dict(mass0=self.mass0, discharge=np.array(self.discharge), wall=self.wall())


class Series(Observer):
    """The VTU series: a frame at every output time not written yet."""

    def __init__(self, out_dir: str, disc: Discretization, point_fields: Callable[[], dict], entries=None):
        self.writer = SeriesWriter(out_dir, disc.domain, entries)
        self.point_fields = point_fields

    def output(self, loop, k, state):
        entries = self.writer.entries
        if k == 0 or entries[-1][0] < state.t - 1e-12 * max(1.0, state.t):
            self.writer.write(state.t, state.u, self.point_fields())

    def remeshed(self, loop, adaptation):
        self.writer.use(loop.disc.domain)

    def arrays(self) -> dict:
        return dict(entry_t=np.array([e[0] for e in self.writer.entries]),
                    entry_file=np.array([e[1] for e in self.writer.entries]))


class Adaptations(Observer):
    """adaptations.csv: one row per new mesh (``rows``: every row of the run, restarts included)."""

    def __init__(self, out_dir: str, rows: list[dict] | None = None):
        self.path = os.path.join(out_dir, ADAPTATIONS)
        self.rows = list(rows) if rows is not None else []
        if rows is None:  # a new run: no rows from an earlier one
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
    """checkpoint.npz at every output time: the state and its BDF2 history, and ``parts``'
    ``arrays()`` (the front, the diagnostics' balance, the series' index, the adaptive mesh)."""

    def __init__(self, out_dir: str, front: FrontRecord, parts: list, mesh: AdaptiveMesh | None = None):
        self.out_dir, self.front, self.parts, self.mesh = out_dir, front, parts, mesh

    def output(self, loop, k, state):
        self.save(loop, state)

    def save(self, loop, state, stop: bool = False) -> None:
        """``stop``: the run ends here (a signal, a failure), so the linear solver's kept
        preconditioners are saved with the state, not rebuilt: a restart then repeats the run that
        was not stopped, which kept them (at an output time both runs build them anew)."""
        self.front.save(self.out_dir)
        linear = loop.disc.stepper.linear
        if stop:
            arrays = linear.kept()
        else:
            linear.reset()
            arrays = {}
        for part in self.parts:
            arrays.update(part.arrays())
        if self.mesh is not None:
            a, dom = self.mesh.adapter, loop.disc.domain
            arrays.update(mesh_p=dom.mesh.p, mesh_t=dom.mesh.t, adapt_keep=a.keep, adapt_count=a.adaptations,
                          adapt_core=a.core if a.core is not None else np.zeros((2, 0)), adapt_since=self.mesh.since,
                          adapt_pending=self.mesh.pending)
        arrays["stopped"] = stop  # between output times: doctor says so even if stopped.vtu was lost
        save_checkpoint(self.out_dir, times=np.array(state.times), states=np.array(state.states),
                        dt_next=state.dt_next, steps=state.steps, rejected=state.rejected, error=state.error,
                        newton_ratio=state.newton_ratio, ratio_age=state.ratio_age, **arrays)
