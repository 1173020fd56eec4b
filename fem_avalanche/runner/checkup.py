"""What a run directory holds, and whether it can be continued: read, never changed.

``check_run(DIR)`` reads DIR/config.toml, the checkpoint, the series, the diagnostics and the
adaptive mesh's history, and asks the restart's own checks (``Simulation.restore``) whether
``run DIR/config.toml --out DIR --restart`` would accept them; nothing in DIR is written, and a
run still writing to DIR (its lock held) is reported, not disturbed.
"""
from __future__ import annotations

import dataclasses
import fcntl
import os
import xml.etree.ElementTree as ET

from ..config import loader as config_mod
from ..errors import AvalancheError, InputError
from ..files import ADAPTATIONS, CHECKPOINT, CONFIG, DIAGNOSTICS, FRONT, LOCK, PVD, STOPPED, STOPPED_PIECES
from . import checkpoint
from .output import count_rows
from .simulation import Simulation

FINISHED, CONTINUES, RUNNING, BROKEN = "finished", "can continue", "running", "cannot continue"


@dataclasses.dataclass
class Checkup:
    """``holds``: one line per thing found; ``status``: FINISHED, CONTINUES, RUNNING or BROKEN;
    ``why``: what decides it (for BROKEN the restart's refusal, naming the file or key)."""
    path: str
    holds: list[str]
    status: str
    why: str

    @property
    def ok(self) -> bool:
        return self.status != BROKEN


def _lock_holder(out_dir: str) -> str | None:
    """The pid of a run holding DIR's lock, or None (a shared lock taken and let go at once)."""
    path = os.path.join(out_dir, LOCK)
    if not os.path.isfile(path):
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    except BlockingIOError:
        return os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
    finally:
        os.close(fd)


def _frames(out_dir: str) -> str:
    path = os.path.join(out_dir, PVD)
    if not os.path.isfile(path):
        return f"{PVD}: none"
    try:
        sets = [(float(d.get("timestep", "")), d.get("file", "")) for d in ET.parse(path).getroot().iter("DataSet")]
    except (ET.ParseError, TypeError, ValueError) as exc:
        return f"{PVD}: unreadable ({type(exc).__name__})"
    missing = sum(not os.path.isfile(os.path.join(out_dir, name)) for _, name in sets)
    span = f", t = {sets[0][0]:g} .. {sets[-1][0]:g}" if sets else ""
    return f"{PVD}: {len(sets)} frames{span}" + (f", {missing} of their files missing" if missing else "")


def check_run(out_dir: str) -> Checkup:
    """The checkup of one run directory (an InputError if DIR is not one).

    Parameters
    ----------
    out_dir : str

    Returns
    -------
    Checkup
        What it holds, its status and why.
    """
    if not os.path.isdir(out_dir):
        raise InputError(f"{out_dir}: no such directory")
    saved = os.path.join(out_dir, CONFIG)
    if not os.path.isfile(saved):
        raise InputError(f"{out_dir}: not a run directory (no {CONFIG})")
    cfg = config_mod.load_saved(saved)
    holds = [f"{CONFIG}: t_end = {cfg.time.t_end:g}" + (f", adaptive to dx_min = {cfg.adapt.dx_min:g}"
                                                         if cfg.adapt.enabled else ""),
             _frames(out_dir), f"{DIAGNOSTICS}: {count_rows(os.path.join(out_dir, DIAGNOSTICS))} steps"]
    if cfg.adapt.enabled:
        holds.append(f"{ADAPTATIONS}: {count_rows(os.path.join(out_dir, ADAPTATIONS))} adaptations")
    holds.append(f"{FRONT}: " + ("present" if os.path.isfile(os.path.join(out_dir, FRONT)) else "none"))
    pid = _lock_holder(out_dir)
    if pid is not None:
        return Checkup(out_dir, holds, RUNNING, f"a run (pid {pid}) is writing to it now; check again when it ends")
    try:
        ck = checkpoint.read(out_dir)
    except InputError as exc:
        return Checkup(out_dir, holds, BROKEN, str(exc))
    t, steps = float(ck["times"][-1]), int(ck["steps"])
    stopped = STOPPED_PIECES if "pieces" in ck else STOPPED
    stop, fields = bool(ck["stopped"]), os.path.isfile(os.path.join(out_dir, stopped))
    if stop or fields:
        where = f"fields in {stopped}" if fields else f"{stopped} was not written; the checkpoint holds the state"
        holds.append(f"{CHECKPOINT}: t = {t:.6g}, step {steps} (saved when the run stopped; {where})")
    else:
        holds.append(f"{CHECKPOINT}: t = {t:.6g}, step {steps} (at an output time)")
    finished = t >= cfg.time.t_end * (1 - 1e-12)
    # a finished run is asked whether a longer one could continue it; the serial backend checks
    # an MPI run's directory too (a restart may change [solver])
    ask = [f"time.t_end={2 * t + 1.0!r}"] if finished else []
    try:
        sim = Simulation(config_mod.load_saved(saved, ask + ['solver.backend="scipy"']))
        sim.restore(out_dir)
    except (AvalancheError, OSError) as exc:
        return Checkup(out_dir, holds, BROKEN, str(exc))
    again = f"fem-avalanche run {saved} --out {out_dir} --restart"
    if finished:
        return Checkup(out_dir, holds, FINISHED, f"at t = {t:g}; to go on, {again} --set time.t_end=T (T > {t:g})")
    return Checkup(out_dir, holds, CONTINUES, f"stopped at t = {t:g} of {cfg.time.t_end:g}; continue with {again}")
