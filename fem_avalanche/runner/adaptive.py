"""The adaptive-mesh component of a run: adapt, transfer, rebuild.

A ``Discretization`` is what a mesh carries: the domain, its ``P1System``, its ``BDF2``
stepper and the fields written with the state, made by a ``build(domain)`` function that the
caller owns. ``AdaptiveMesh`` decides when
the mesh is due (``Adapter.due``) and moves the state, all of its BDF2 history, to a mesh adapted
to it: the transfer keeps the lumped mass sum_i m_i h_i exactly (``Transfer``), and the inflow
values (h_in, A_in) are held again. Where the new mesh would change h or A at an old dof by more than
``transfer_tol`` tolerances of the step's error control, the old size there is kept
(``Adapter.keep_sizes``) and the mesh made again, ``keep_passes`` times at most.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import InputError
from ..meshing.adapt import Adapter
from ..meshing.domain import Domain
from ..meshing.transfer import Transfer, dof_sizes, transfer_errors
from ..solver.assembly import P1System, lumped_mass
from ..solver.timestep import BDF2, State

KEEP_PASSES = 3  # meshes made again with kept sizes, at most, per adaptation
ADAPT_COLUMNS = ["t", "step", "nodes_before", "nodes", "transfer_error", "seconds"]


@dataclass
class Discretization:
    """A mesh and what is built on it; ``point_fields``: fields on the mesh's nodes that the
    output writes beside h and A (a varying inclination's phi and delta0).

    Attributes
    ----------
    domain : Domain
    system : P1System
    stepper : BDF2
    point_fields : dict of str to ndarray
    """
    domain: Domain
    system: P1System
    stepper: BDF2
    point_fields: dict = dataclasses.field(default_factory=dict)


@dataclass(frozen=True)
class Adaptation:
    """One mesh adaptation: a row of adaptations.csv. ``transfer_error``: the largest change of h
    or A at an old dof, in tolerances (atol + rtol |u|) of the step's error control."""
    t: float
    step: int
    nodes_before: int
    nodes: int
    transfer_error: float
    seconds: float

    def row(self) -> dict:
        return dataclasses.asdict(self)


class AdaptiveMesh:
    """Adapt + transfer + rebuild, for ``TimeLoop`` (and any loop of BDF2 steps).

    ``since`` counts the steps since the last adaptation, and ``pending`` says that the last step
    found the mesh due and it has not followed yet (a checkpoint keeps both: a run stopped right
    after such a step adapts first when it continues, as the run that was not stopped did).
    ``domain``: the current mesh (the last one ``adapt`` made, or the one it was built on).

    Parameters
    ----------
    adapter : Adapter
        Makes the meshes.
    build : callable
        domain -> Discretization, for each new mesh.
    inflow : (float, float)
        (h, A) held at inflow dofs.
    transfer_tol : float
        The largest change of a transfer at an old dof, in tolerances (0: unchecked).
    atol, rtol : float
        The error control's tolerances that measure it.
    keep_passes : int, optional
        Meshes made again with kept sizes, at most (default ``KEEP_PASSES``).
    check : bool
        Measure the transfer's change at all.
    domain : Domain, optional
        The mesh it starts on.
    """

    def __init__(self, adapter: Adapter, build: Callable[[Domain], Discretization], inflow: tuple[float, float],
                 transfer_tol: float = 0.0, atol: float = 1.0, rtol: float = 0.0, keep_passes: int | None = None,
                 check: bool = True, domain: Domain | None = None):
        self.adapter, self.build, self.inflow, self.domain = adapter, build, inflow, domain
        self.transfer_tol, self.atol, self.rtol = transfer_tol, atol, rtol
        self.keep_passes = KEEP_PASSES if keep_passes is None else keep_passes
        self.check = check
        self.since, self.pending = 0, False

    def due(self, disc: Discretization, u: np.ndarray) -> bool:
        """After an accepted step: whether the mesh should follow the state now."""
        self.since += 1
        self.pending = self.adapter.due(disc.domain, u, self.since)
        return self.pending

    def adapt(self, disc: Discretization, state: State) -> tuple[Discretization, State, Adaptation]:
        """The state on a mesh adapted to it, the new discretization, and what was done."""
        start = time.perf_counter()
        old, S_old = disc.domain, disc.system
        space = S_old.space  # the reductions over a distributed mesh's ranks (or the whole, on one)
        new = self.adapter.adapted(old, state.u)
        worst = 0.0
        for attempt in range(self.keep_passes + 1):
            # a mesh on trial needs only its mass and inflow dofs: the system is built for the one kept
            mass, held = lumped_mass(new), new.boundary_dofs("inflow")
            T = Transfer(old, new)
            last = self._hold(T(state.u, S_old.mass, mass, held=held), held)
            if not self.check:
                break
            err = transfer_errors(old, new, state.u, last, self.atol, self.rtol)
            worst = space.max(err) if space.distributed else float(err.max(initial=0.0))
            bad = err > self.transfer_tol
            if not self.transfer_tol or space.all(not bad.any()) or attempt == self.keep_passes:
                break
            pts, sizes = old.dof_coords[:, :len(bad)][:, bad], dof_sizes(old)[:len(bad)][bad]
            if space.distributed:  # every rank keeps every rank's sizes
                pts = np.concatenate(space.mpi.allgather(pts), axis=1)
                sizes = np.concatenate(space.mpi.allgather(sizes))
            self.adapter.keep_sizes(pts, sizes)
            new = self.adapter.adapted(old, state.u, again=True)
        states = [self._hold(T(u, S_old.mass, mass, held=held), held) for u in state.states[:-1]] + [last]
        if self.adapter.pieces is not None:  # the same mesh on other ranks' shares, if out of balance
            new, states = self.adapter.pieces.rebalanced_piece(new, self.adapter.core_zones, states)
        # the old mesh's solver (PETSc's matrix and hypre's hierarchies) is not needed any more:
        # freed before the new one is built, so that an adaptation does not hold both
        disc.stepper.linear.close()
        built = self.build(new)
        self.since, self.pending, self.domain = 0, False, new
        done = Adaptation(t=state.t, step=state.steps, nodes_before=old.nodes, nodes=new.nodes,
                          transfer_error=float(worst), seconds=time.perf_counter() - start)
        return built, dataclasses.replace(state, states=states), done

    def _hold(self, u: np.ndarray, held: np.ndarray) -> np.ndarray:
        """u with the values the stepper holds at the inflow dofs (``BDF2.u_dirichlet``)."""
        n = len(u) // 2
        u[held], u[n + held] = self.inflow
        return u

    def save(self) -> dict:
        """The checkpoint's arrays of the adaptive mesh: the current mesh (nodes, cells), the
        adapter's record and the counters."""
        assert self.domain is not None, "an AdaptiveMesh is saved once it has a mesh (domain)"
        pieces = self.adapter.pieces
        if pieces is not None:  # distributed: the mesh is made again from the adapter's record
            return dict(mesh_p=np.zeros((2, 0)), mesh_t=np.zeros((3, 0), np.int64), adapt_owner=pieces.owner,
                        adapt_since=self.since, adapt_pending=self.pending, **self.adapter.save())
        return dict(mesh_p=self.domain.mesh.p, mesh_t=self.domain.mesh.t, adapt_since=self.since,
                    adapt_pending=self.pending, **self.adapter.save())

    def restore(self, ck: dict) -> Domain:
        """The mesh of a checkpoint (``save``'s arrays), made again on this adapter's base mesh; an
        InputError if it is not one of them. A distributed mesh's is made again from the marked
        elements and kept sizes it was made for, on the base cells' owners it had if the rank count
        is the same (else shared anew)."""
        pieces = self.adapter.pieces
        if (pieces is not None) != (ck["mesh_p"].shape[1] == 0):
            raise InputError("its adaptive mesh was written " + ("in one process (continue it without MPI or"
                             " with solver.backend = scipy)" if pieces is not None else "by MPI ranks on the"
                             " distributed mesh (continue it under mpirun, with the petsc backend)"))
        self.adapter.restore(ck)
        if pieces is not None:
            owner, size = ck.get("adapt_owner"), pieces.comm.getSize()
            if owner is not None and len(owner) == pieces.forest.ncells and len(np.unique(owner)) == size \
                    and owner.max(initial=0) < size:
                pieces.owner = np.asarray(owner, np.int64)
            else:
                pieces.balance(self.adapter.core_zones)
            # as the run kept it: in balance (no state is on the mesh yet, so nothing moves)
            self.domain = pieces.balanced(pieces.make(self.adapter.core_zones), self.adapter.core_zones)
            self.since, self.pending = int(ck["adapt_since"]), bool(ck["adapt_pending"])
            return self.domain
        try:
            self.domain = self.adapter.domain_of(ck["mesh_p"], ck["mesh_t"])
        except (InputError, IndexError, ValueError) as exc:
            raise InputError(f"its adaptive mesh is not one of this base mesh ({exc})") from None
        self.since, self.pending = int(ck["adapt_since"]), bool(ck["adapt_pending"])
        return self.domain
