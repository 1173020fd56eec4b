"""A built run carried out in its directory: the directory rule and lock, the restart's checks
before anything is written, the loop, the save of a stopped run, and the summary.

``execute(sim, out_dir, restart, overwrite)`` is what ``Simulation.run`` does: if the run stops
(the time step collapses, a signal, a full disk), the last accepted state is written out and
checkpointed before ``RunError`` is raised, so nothing computed is lost.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from .. import ranks
from ..errors import ArgumentError, Named, SolveError, cooperative_stop, interrupted
from ..files import (
    ADAPTATIONS,
    CHECKPOINT,
    CONFIG,
    RANKS,
    RUN_FILES,
    STOPPED,
    STOPPED_PIECES,
    atomic_text,
    listed_frames,
    prepare_out,
    run_lock,
    start_manifest,
    write_csv,
)
from ..meshing.adapt import AdaptError
from ..progress import report, warn
from ..solver.timestep import State, TimeStepError
from . import checkpoint
from .loop import TimeLoop, output_times


class RunError(Named, SolveError):
    """The run stopped; its last state is saved (the message says where, and names ``restart``)."""


@dataclass(frozen=True)
class RunSummary:
    """What a run did: the final time and state's extrema, the mass drift (closed domains: round-off),
    the front speed (slope of the mean A-centroid), the solver's work, and, on an adaptive mesh, the
    adaptations and the largest transfer error (in tolerances).

    Attributes
    ----------
    t : float
        The time reached.
    steps, rejected : int
        Accepted steps, and step attempts rejected (error or Newton), over the whole run.
    mass_drift : float
        Total mass at t over the first, minus 1 (round-off on a closed domain; an open one's flux
        balance is in diagnostics.csv).
    h_min, h_max, A_max : float
        Extrema of the final state.
    A_min_raw : float
        The smallest A of any step before clipping (how far below 0 Newton's A went).
    front_speed : float
        Slope of the mean A-centroid against t (nan with fewer than 3 steps).
    newton_per_step, krylov_per_step : float
        Mean iterations per accepted step.
    wall_seconds : float
        Wall time of the run, restarts added up.
    mesh : str
        The final mesh's description.
    out_dir : str
        The run directory.
    adaptations : int or None
        Mesh adaptations (None on a fixed mesh).
    transfer_error_max : float or None
        The largest change of a transfer, in tolerances of the error control (None on a fixed mesh).
    ranks : tuple of dict or None
        A distributed mesh's ranks, as ranks.csv has them: each one's owned and ghost nodes, cells,
        ghost exchanges and peak memory (None on one process or a replicated mesh).
    """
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
    ranks: tuple | None = None


def execute(sim, out_dir: str, restart: bool = False, overwrite: bool = False) -> RunSummary:
    """Run ``sim`` (a ``Simulation``) to time.t_end into out_dir (see ``Simulation.run``)."""
    if not out_dir:
        raise ArgumentError("{out_dir} must name a directory", "out_dir")
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ArgumentError("{out_dir} {v} exists and is not a directory", "out_dir", v=out_dir)
    # under MPI rank 0 checks out_dir for all ranks (ranks.on_root): the others could see what it
    # has begun to write and stop alone, leaving it waiting for them
    if restart:
        ranks.on_root(prepare_out, out_dir, True, False, RUN_FILES)
        start = sim.restore(out_dir)  # checked before anything is written
    else:  # refused before the lock file is made: a refused directory is left as it was
        ranks.on_root(prepare_out, out_dir, False, overwrite, RUN_FILES, series=True, remove=False,
                      recognised=checkpoint.recognised)
    ranks.barrier()  # every MPI rank has read its restart before rank 0 writes to out_dir
    ranks.on_root(os.makedirs, out_dir, exist_ok=True)
    with run_lock(out_dir):
        if not restart:
            ranks.on_root(prepare_out, out_dir, False, overwrite, RUN_FILES, series=True,
                          recognised=checkpoint.recognised)
            start = sim.begin(out_dir)
        # what this run writes, before it writes it (a restart of a run from before manifests: its frames too)
        ranks.on_root(start_manifest, out_dir, [*RUN_FILES, *(listed_frames(out_dir) if restart else ())])
        report("run", f"mesh: {sim.domain.describe()}", out_dir=out_dir, restart=restart)
        report("run", f"scheme: {sim.cfg.scheme.describe()}")
        sim.cfg.scheme.warn_if_coarse(sim.front_dx)
        return _run(sim, out_dir, start)


def _run(sim, out_dir: str, start) -> RunSummary:
    rec = start.records
    loop = TimeLoop(sim.disc, rec.observers(), start.mesh)
    atomic_text(os.path.join(out_dir, CONFIG), sim.cfg.to_toml())
    for name in (STOPPED, STOPPED_PIECES):
        stale = os.path.join(out_dir, name)
        if os.path.exists(stale) and ranks.is_root():
            os.unlink(stale)
    with cooperative_stop():  # a stop lands after a step (check_stop), not inside one
        try:
            state = loop.run(start.state, output_times(sim.cfg.output.interval, sim.cfg.time.t_end,
                                                       start.first_output))
        except (TimeStepError, AdaptError, KeyboardInterrupt, OSError, SystemError) as exc:
            if isinstance(exc, SystemError) and not interrupted(exc):
                raise
            _save_stopped(sim, exc, loop, rec, out_dir)
    rec.diagnostics.close()
    sim.state = state
    return _summary(sim, out_dir, state, rec, loop)


def _save_stopped(sim, exc: BaseException, loop: TimeLoop, rec, out_dir: str):
    """Keep the steps after the last output (a restart continues from there), then raise RunError."""
    state = loop.latest
    assert state is not None  # the loop began with one
    if loop.mesh is not None and state.u.shape != (2 * sim.system.n,):  # the new mesh was built
        raise RunError("{exc}: the adaptation failed, after the last checkpoint in {out_dir}; continue from it"
                       " with {restart}", "restart", exc=str(exc), out_dir=out_dir) from exc
    try:
        rec.checkpoints.save(loop, state, stop=True)
        rec.series.writer.write_single(os.path.join(out_dir, _stopped(sim)), state.u, loop.disc.point_fields)
        _ranks(sim, out_dir, loop)  # what each rank held, up to the stop
    except OSError as again:  # a full disk: the last checkpoint written stays whole (atomic writes)
        raise RunError("{exc}; saving the state failed too ({again}): the last complete checkpoint in"
                       " {out_dir} is kept; free space and continue with {restart}", "restart", exc=str(exc),
                       again=str(again), out_dir=out_dir) from exc
    finally:
        rec.diagnostics.close()
    sim.state = state
    why = "interrupted" if interrupted(exc) else str(exc)
    detail = getattr(loop.disc.stepper, "last_failure", "")
    err = RunError("{why}. The last accepted state (t = {t:.6g}, step {steps}) is saved in {out_dir}"
                   " ({checkpoint}; fields in {stopped}); continue with {restart}", "restart",
                   why=why + (f"; last Newton failure: {detail}" if detail else ""), t=state.t, steps=state.steps,
                   out_dir=out_dir, checkpoint=CHECKPOINT, stopped=_stopped(sim))
    raise err from exc


def _ranks(sim, out_dir: str, loop: TimeLoop) -> tuple | None:
    """Each rank's row of ranks.csv (written by rank 0; every rank gets them all), or None."""
    space = loop.disc.system.space
    if not space.distributed:
        return None
    rows = tuple(space.mpi.allgather(space.row(loop.disc.domain.mesh.t.shape[1])))
    write_csv(os.path.join(out_dir, RANKS), list(rows))
    return rows


def _stopped(sim) -> str:
    """The file of a stopped run's state: a PVTU and its pieces on a distributed mesh."""
    return STOPPED_PIECES if sim.distributed else STOPPED


def _summary(sim, out_dir: str, state: State, rec, loop: TimeLoop) -> RunSummary:
    S, diag = loop.disc.system, rec.diagnostics
    V = S.space
    h, A = V.own(state.u[: S.n]), V.own(state.u[S.n:])
    adapted = rec.adaptations.summary() if rec.adaptations is not None else {}
    tol = sim.cfg.adapt.transfer_tol
    if loop.mesh is not None and adapted and tol and adapted["transfer_error_max"] > tol:
        warn("adapt", f"a new mesh changed the fields by {adapted['transfer_error_max']:.2g} tolerances, more"
                      f" than adapt.transfer_tol = {tol:g} allows, after {loop.mesh.keep_passes} remakes of the"
                      f" mesh (see {ADAPTATIONS}); lower adapt.dx_max")
    return RunSummary(t=state.t, steps=state.steps, rejected=state.rejected, ranks=_ranks(sim, out_dir, loop),
                      mass_drift=S.total_mass(state.u) / diag.mass0 - 1.0, h_min=V.min(h),
                      h_max=V.max(h), A_max=V.max(A), mesh=loop.disc.domain.describe(), out_dir=out_dir,
                      **diag.summary(), **adapted)
