"""A run member as an MPI job: ``[sweep] ranks = N`` starts each run member as
``LAUNCHER PYTHON -m fem_avalanche.cli run CONFIG --out DIR``, from the Dask worker that holds it.

The launcher is ``mpirun -n {ranks}`` by default (``srun -n {ranks}`` on a SLURM allocation);
``python`` is the interpreter with petsc4py (docs/parallel.md). The member's resolved config is
written to ``SWEEP/.launch/NAME.toml`` (outside ``members/``, where the run would find a foreign
file), the job's output to ``NAME.log`` beside it. The job watches the sweep's STOP file
(``run --stop-file``; a signal to mpirun reaches the ranks late): when the sweep stops, every rank
saves the state after its step and the job exits 1, to be continued by the next ``sweep`` as an
in-process member would be.
"""
from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import time

from ..errors import AvalancheError, InputError, SolveError
from ..files import CHECKPOINT, atomic_text
from ..runner import checkpoint

MAX_RANKS = 4096
LAUNCHER = "mpirun -n {ranks}"
LAUNCH_DIR = ".launch"  # in the sweep's directory
POLL = 0.2  # seconds between looks at the job and at the sweep's STOP file
STOP_WAIT = 180.0  # seconds a job has to stop after the STOP file, before its launcher is sent SIGTERM


class MemberStopped(AvalancheError):
    """The job stopped (SIGTERM, the sweep's STOP file) with its state saved; the sweep continues it."""


def settings(sw: dict, here: str, where: str) -> dict | None:
    """``ranks``, ``launcher``, ``python`` of a [sweep] table, checked (None: members in process)."""
    ranks = sw.get("ranks", 1)
    if not isinstance(ranks, int) or isinstance(ranks, bool) or not 1 <= ranks <= MAX_RANKS:
        raise InputError(f"sweep.ranks must be an integer in [1, {MAX_RANKS}], got {ranks!r} ({where})")
    if ranks == 1 and "launcher" not in sw:
        return None
    launcher = sw.get("launcher", LAUNCHER)
    if not isinstance(launcher, str) or not launcher.strip():
        raise InputError(f"sweep.launcher must be a command such as {LAUNCHER!r}, got {launcher!r} ({where})")
    try:
        words = [w.replace("{ranks}", str(ranks)) for w in shlex.split(launcher)]
    except ValueError as exc:
        raise InputError(f"sweep.launcher: {exc} ({where})") from None
    if shutil.which(words[0]) is None:
        raise InputError(f"sweep.launcher: {words[0]!r} is not a command on this machine ({where})")
    python = sw.get("python", "")
    if not isinstance(python, str):
        raise InputError(f"sweep.python must name a Python interpreter, got {python!r} ({where})")
    python = os.path.normpath(os.path.join(here, python)) if python else sys.executable
    if not (os.path.isfile(python) and os.access(python, os.X_OK)):
        raise InputError(f"sweep.python: {python} is not an executable ({where})")
    return dict(ranks=ranks, command=words, python=python)


def run(launch: dict, name: str, cfg, out: str, sweep_dir: str, stop_file: str) -> None:
    """Run (or continue, from DIR's checkpoint) one member as a job; raise if it did not end."""
    if os.path.exists(stop_file):  # the sweep is stopping (the job would refuse the file as its input)
        raise MemberStopped("not started: the sweep is stopping; the next sweep runs it")
    folder = os.path.join(sweep_dir, LAUNCH_DIR)
    os.makedirs(folder, exist_ok=True)
    config = os.path.join(folder, f"{name}.toml")
    atomic_text(config, cfg.to_toml())
    restart = os.path.exists(os.path.join(out, CHECKPOINT))
    argv = [*launch["command"], launch["python"], "-m", "fem_avalanche.cli", "run", config, "--out", out,
            "--restart" if restart else "--force", "--stop-file", stop_file]
    # one core per rank: numba's threads would only contend with the other ranks and workers
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    # Open MPI's grace for a SIGTERM (odls_base_sigkill_timeout) is left as it is: mpirun waits twice
    # that long at any exit but success, also after a stop by the file, which is the way stops come here
    log = os.path.join(folder, f"{name}.log")
    with open(log, "a") as f:
        f.write(f"$ {shlex.join(argv)}\n")
        f.flush()
        job = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        try:
            _wait(job, stop_file)
        finally:
            if job.poll() is None:  # this worker is going away (an error, a kill): leave no job running
                job.send_signal(signal.SIGTERM)
                job.wait()
    if job.returncode == 0:
        return
    said = _last_error(log)
    if job.returncode == 2:
        raise InputError(f"the MPI job refused its input: {said} ({log})")
    saved = _saved(out)
    if job.returncode == 1 and saved:
        raise MemberStopped(f"stopped at t = {saved}, its state saved: {said}; the next sweep continues it")
    raise SolveError(f"the MPI job ended with status {job.returncode} ({said or 'no message'}; {log});"
                     + (f" its last checkpoint (t = {saved}) is kept, the next sweep continues from it" if saved
                        else " no checkpoint was written"))


def _wait(job, stop_file: str) -> None:
    """Wait for the job; once the STOP file appears, give it STOP_WAIT seconds to stop by itself."""
    asked = None
    while job.poll() is None:
        if asked is None and os.path.exists(stop_file):
            asked = time.monotonic()
        if asked is not None and time.monotonic() - asked > STOP_WAIT:
            job.send_signal(signal.SIGTERM)
            job.wait()
        time.sleep(POLL)


def _saved(out: str) -> str:
    try:
        return f"{float(checkpoint.read(out)['times'][-1]):.6g}"
    except InputError:
        return ""


def _last_error(log: str) -> str:
    with open(log, errors="replace") as f:
        lines = [line.strip() for line in f if line.strip()]
    errors = [line for line in lines if line.startswith("error:")]
    return (errors or lines or [""])[-1][:300]


def nodes(out: str) -> int:
    """Unknowns per field of the run's last mesh (as an in-process member reports them)."""
    return int(checkpoint.read(out)["states"].shape[1] // 2)
