"""Which linear algebra a run's Newton steps use: scipy's on one process, or PETSc's on one or many
MPI ranks (``solver.backend``)."""
from __future__ import annotations

from .. import ranks
from ..errors import InputError
from ..progress import warn
from .linalg import LinearSolver
from .petsc import PETScLinearSolver

MIN_NODES_PER_RANK = 16  # a partition of fewer may leave a rank none (PT-Scotch's parts)

_warned: list = []  # once per process: an adaptive run builds a solver for every mesh


def resolved(s) -> str:
    """``solver.backend`` with ``auto`` decided: petsc under an MPI launcher, else scipy."""
    if s.backend != "auto":
        return s.backend
    return "petsc" if ranks.under_mpi() else "scipy"


def distributed(s) -> bool:
    """Whether a run's mesh is distributed: with the petsc backend, on any number of ranks (a fixed
    mesh by ``solver.distributed``, an adaptive one by ``solver.adapted``)."""
    return resolved(s) == "petsc"


def check_ranks(dofs: int) -> None:
    """Refuse more ranks than a mesh of this many dofs gives a share each (bad input, known
    before any step)."""
    if ranks.size() > 1 and dofs < MIN_NODES_PER_RANK * ranks.size():
        raise InputError(f"{ranks.size()} MPI ranks for a mesh of {dofs} nodes: each rank needs"
                         f" {MIN_NODES_PER_RANK} or more of its own; use at most {dofs // MIN_NODES_PER_RANK}"
                         " ranks, or a finer mesh")


def linear_solver(s):
    """The solver that the ``[solver]`` section (settings.SolverOptions) asks for: scipy's
    ``LinearSolver`` or PETSc's (petsc.py); ``backend = "auto"`` is PETSc's under an MPI launcher."""
    if resolved(s) == "petsc":
        return PETScLinearSolver.from_options(s)
    if s.petsc_options and not _warned:
        _warned.append(s.petsc_options)
        warn("solver", f"solver.petsc_options is set, but this run solves with scipy (solver.backend = {s.backend}):"
                       " it is not used")
    if ranks.size() > 1:
        raise InputError(f"solver.backend = scipy solves on one process, and this run has {ranks.size()} MPI"
                         " ranks: use petsc (or auto)")
    return LinearSolver.from_options(s)
