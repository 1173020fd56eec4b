"""MPI ranks of one run: which rank this is, and the few collective decisions the run loop takes.

A run under ``mpirun -n N`` keeps the whole mesh and state on every rank (a replicated mesh, as
deal.II's ``parallel::shared::Triangulation``): every rank does the same serial work on the same
numbers, so it takes the same decisions (time steps, Newton stops, adaptations); only the linear
solves are distributed (``solver.petsc``). Rank 0 alone writes files and prints; the others write
nothing. A stop (a signal, a stop file) is agreed on by all ranks after each step, so that all of
them leave the loop at the same step.

Without MPI (no launcher in the environment) nothing here imports mpi4py, and every function is
the one-process answer.
"""
from __future__ import annotations

import os
import pickle
import sys
import time
from typing import Any

# set by the MPI launchers (Open MPI, MPICH/Hydra, PMIx, Slurm's srun)
_LAUNCHER_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS")

_comm = None
_checked = False
_leaving: Any = None  # a communicator of its own for leave_together, whatever collective the others are in


def under_mpi() -> bool:
    """Whether this process was started by an MPI launcher (``mpirun``, ``srun``)."""
    return any(v in os.environ for v in _LAUNCHER_VARS)


def comm():
    """mpi4py's COMM_WORLD when started by an MPI launcher and mpi4py imports, else None."""
    global _comm, _checked
    if not _checked:
        _checked = True
        if under_mpi():
            petsc_path()
            try:
                from mpi4py import MPI
            except ImportError:
                _comm = None
            else:
                _comm = MPI.COMM_WORLD
                global _leaving
                _leaving = _comm.Dup()  # collective: every rank asks for comm() first at the same point
                _share_cores()
    return _comm


def _share_cores() -> None:
    """numba's threads per rank: this machine's cores over the ranks on it (mpirun -n 2 on two
    cores: one each, not two each fighting for them)."""
    local = int(os.environ.get("OMPI_COMM_WORLD_LOCAL_SIZE", os.environ.get("MPI_LOCALNRANKS", "1")))
    if local > 1 and "NUMBA_NUM_THREADS" not in os.environ:
        import numba
        most = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # set when numba.config is read
        numba.set_num_threads(max(1, min(most, (os.cpu_count() or 1) // local)))


def size() -> int:
    c = comm()
    return 1 if c is None else c.Get_size()


def rank() -> int:
    c = comm()
    return 0 if c is None else c.Get_rank()


def is_root() -> bool:
    """Whether this rank writes files and prints (rank 0; the only one without MPI)."""
    return rank() == 0


def barrier() -> None:
    """Wait for every rank (used once a run's input is checked on all of them, before rank 0
    writes anything, so that no rank checks a directory another is already writing)."""
    c = comm()
    if c is not None and c.Get_size() > 1:
        c.Barrier()


def on_root(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on rank 0 alone, its result or the error it raised given to every
    rank, which return or raise it alike. For a decision that reads the file system: rank 0 may
    already be writing what another rank would read, and ranks that decided apart would each wait
    for the other in a different collective."""
    return _at_root(fn, args, kwargs, share=True)


def root_only(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` on rank 0 alone: its result there (None on the others), the error
    it raised on every rank alike. For what only rank 0 may hold (the whole mesh of a distributed
    one, before it hands out the pieces)."""
    return _at_root(fn, args, kwargs, share=False)


def _at_root(fn, args, kwargs, share: bool):
    c = comm()
    if c is None or c.Get_size() == 1:
        return fn(*args, **kwargs)
    result = error = None
    if c.Get_rank() == 0:
        try:
            result = fn(*args, **kwargs)
        except BaseException as exc:  # a stop too: the others must not wait for an answer
            error = exc
    sent = error
    try:
        pickle.dumps(error)
    except Exception:
        sent = RuntimeError(f"{type(error).__name__}: {error}")
    if share:
        result, received = c.bcast((result, sent), root=0)
    else:
        received = c.bcast(sent, root=0)
    if received is not None:
        raise error if error is not None else received
    return result


LEAVE_WAIT = 60.0  # seconds a rank that stops with an error waits for the others to stop with it


def leave_together() -> bool:
    """Wait, up to LEAVE_WAIT seconds, for every rank to get here too (each leaving with an error,
    having taken the same decision): True if they did, or without MPI. False: this rank stops alone
    while the others wait for it in some collective, and the job would hang: ``abort`` it."""
    c = comm()
    if c is None or c.Get_size() == 1:
        return True
    request, deadline = _leaving.Ibarrier(), time.monotonic() + LEAVE_WAIT
    while not request.Test():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def abort(code: int) -> None:
    """End every rank of the job now (MPI_Abort); mpirun exits non-zero and names this rank."""
    comm().Abort(code)


def any_rank(flag: bool) -> bool:
    """True on every rank if it is True on any (a stop that reached one rank stops all)."""
    c = comm()
    if c is None or c.Get_size() == 1:
        return flag
    from mpi4py import MPI
    return bool(c.allreduce(bool(flag), op=MPI.LOR))


# Open MPI 4's mpirun, sent SIGTERM or SIGINT, sends the ranks SIGCONT, then SIGTERM this many
# seconds later and SIGKILL as many after that (MCA odls_base_sigkill_timeout, 1 unless set): the
# ranks have that long to save, which a large state may need more than
GRACE_PARAM = "odls_base_sigkill_timeout"
GRACE_NEEDED = 30.0
SYSTEM_MCA_FILE = "/etc/openmpi/openmpi-mca-params.conf"  # Debian's


def stop_grace() -> float | None:
    """Seconds Open MPI's mpirun gives its ranks to save after it passes a stop on; None outside Open MPI."""
    if "OMPI_COMM_WORLD_SIZE" not in os.environ:
        return None
    value = os.environ.get("OMPI_MCA_" + GRACE_PARAM)
    files = [os.path.expanduser("~/.openmpi/mca-params.conf"), SYSTEM_MCA_FILE]
    if "OPAL_PREFIX" in os.environ:
        files.append(os.path.join(os.environ["OPAL_PREFIX"], "etc", "openmpi-mca-params.conf"))
    for name in files if value is None else ():
        try:
            with open(name, errors="replace") as f:
                for line in f:
                    key, eq, given = line.split("#")[0].partition("=")
                    if eq and key.strip() == GRACE_PARAM:
                        value = given.strip()
        except OSError:
            continue
        if value is not None:
            break
    try:
        return float(value) if value is not None else 1.0
    except ValueError:
        return 1.0


def stop_warning() -> str | None:
    """A line for the user when a stop sent to mpirun would kill the ranks before they save."""
    grace = stop_grace()
    if grace is None or grace >= GRACE_NEEDED:
        return None
    return (f"mpirun passes SIGTERM or Ctrl-C on to the ranks {grace:g} s late and SIGKILLs them {grace:g} s"
            f" after that, maybe before they have saved: stop with --stop-file, or set"
            f" OMPI_MCA_{GRACE_PARAM}={GRACE_NEEDED:g} (docs/parallel.md)")


def petsc_path() -> None:
    """Make Debian's petsc4py importable: its package is found through /usr/lib/petsc, an
    alternative that only PETSc's -dev package sets; without it, through the real-number build in
    /usr/lib/petscdir (what ``PETSC_DIR`` would name)."""
    if "PETSC_DIR" in os.environ or os.path.isdir("/usr/lib/petsc"):
        return
    root = "/usr/lib/petscdir"
    if not os.path.isdir(root):
        return
    for version in sorted(os.listdir(root), reverse=True):
        for build in sorted(os.listdir(os.path.join(root, version))):
            site = os.path.join(root, version, build, "lib", "python3", "dist-packages")
            if build.endswith("-real") and os.path.isdir(os.path.join(site, "petsc4py")):
                os.environ["PETSC_DIR"] = os.path.join(root, version, build)
                if site not in sys.path:
                    sys.path.append(site)
                return
