"""Result files: their names, the output-directory rule and its lock, and atomic writes.

Every file is written to a temporary name in the same directory and renamed into place, so a
crash never leaves a half-written file. CSV cells keep integers exact and floats round-trip.
"""
from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
import re
import tempfile
import xml.etree.ElementTree as ET

import numpy as np

from . import ranks
from .errors import ArgumentError

# A run directory
CONFIG = "config.toml"
PVD = "fields.pvd"  # the ParaView series (its VTU frames are listed in it)
DIAGNOSTICS = "diagnostics.csv"
CHECKPOINT = "checkpoint.npz"
FRONT = "front.npz"
ADAPTATIONS = "adaptations.csv"  # one row per mesh adaptation of an adaptive run
STOPPED = "stopped.vtu"  # the state a stopped run saved (not part of the series)
LOCK = ".fem-avalanche.lock"
FRONT_FRAMES = ("front_frames.csv", "front_frames.npz")  # analyze's record of the frames
RUN_FILES = (PVD, DIAGNOSTICS, CONFIG, CHECKPOINT, FRONT, STOPPED, ADAPTATIONS,
             # what analyze/render derived from an old run would be stale
             *FRONT_FRAMES, "front.png", "h.gif")


def atomic_write(path: str, write) -> None:
    """Call write(tmp_path), then rename tmp_path to path (on MPI rank 0 only: ranks.py)."""
    if not ranks.is_root():
        return
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_text(path: str, text: str) -> None:
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    atomic_write(path, write)


def csv_cell(v) -> str:
    """A CSV cell: strings as they are, integers exactly, floats to round-trip precision."""
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def write_csv(path: str, rows, columns=None) -> None:
    """Rows (dicts) as CSV, atomically; ``columns`` default to the first row's keys."""
    rows = list(rows)
    columns = list(columns or (rows[0] if rows else []))
    text = io.StringIO()
    w = csv.writer(text, lineterminator="\n")  # quotes a cell with a comma (a message)
    w.writerow(columns)
    w.writerows([csv_cell(r[c]) for c in columns] for r in rows)
    atomic_text(path, text.getvalue())


def write_json(path: str, data: dict) -> None:
    atomic_text(path, json.dumps(data, indent=2) + "\n")


def prepare_out(out: str, restart: bool, overwrite: bool, names, series: bool = False, remove: bool = True) -> None:
    """The output-directory rule: refuse a non-empty ``out`` unless ``restart`` (then it must hold a
    checkpoint) or ``overwrite``, and that only where ``out`` holds results of the same kind (a run's
    fields.pvd or checkpoint for a ``series``, else the first of ``names``): a folder of other files
    is never written into. With ``remove``, overwrite then removes ``names`` and, for a run's
    ``series``, the frames its fields.pvd lists and the pictures render made of them, and nothing
    else; without it nothing is removed (results that are written whole, atomically, replace the
    old ones only once they exist). Call it only once the new input is checked."""
    if not out:
        raise ArgumentError("{out} must name a directory", "out")
    if restart:
        if not os.path.exists(os.path.join(out, CHECKPOINT)):
            raise ArgumentError("{restart}: no {name} in {path}", "restart", name=CHECKPOINT, path=out)
        return
    if os.path.exists(out) and not os.path.isdir(out):
        raise ArgumentError("{out} {path} exists and is not a directory", "out", path=out)
    present = [n for n in os.listdir(out) if n != LOCK] if os.path.isdir(out) else []
    if not present:
        return
    if not overwrite:
        raise ArgumentError("output directory {path} is not empty; use {overwrite} to replace its results"
                            + (" or {restart} to continue the run" if series else ""),
                            "overwrite", *(("restart",) if series else ()), path=out)
    # a run's frames or checkpoint, or its lock: a run killed before its first frame has only that
    markers = (PVD, CHECKPOINT, LOCK) if series else tuple(names)[:1]
    if not any(os.path.exists(os.path.join(out, m)) for m in markers):
        raise ArgumentError("output directory {path} holds files but no earlier results of this kind ({m}):"
                            " {overwrite} replaces results only; choose another directory", "overwrite", path=out,
                            m=" or ".join(markers[:2]))
    if not remove or not ranks.is_root():
        return
    stale = set(names)
    if series:
        stale |= set(listed_frames(out)) | {n for n in present if re.fullmatch(r"h_t[-+.0-9e]+\.png", n)}
    for name in present:  # only what the command wrote; anything else stays
        if name in stale:
            os.unlink(os.path.join(out, name))


def listed_frames(out: str) -> list[str]:
    """The VTU files an existing fields.pvd lists (none if it is missing or unreadable)."""
    try:
        root = ET.parse(os.path.join(out, PVD)).getroot()
    except (OSError, ET.ParseError):
        return []
    return [os.path.basename(d.get("file", "")) for d in root.iter("DataSet") if d.get("file")]


_HELD: set = set()


@contextlib.contextmanager
def run_lock(out_dir: str):
    """Hold DIR/.fem-avalanche.lock (flock: released even if the process is killed); a second
    command writing into the same directory is refused. Re-entrant within one process. Under MPI
    rank 0 holds it, and a refusal is raised on every rank."""
    key = os.path.realpath(out_dir)
    if key in _HELD:
        yield
        return
    fd = ranks.on_root(_lock, out_dir)
    if not ranks.is_root():  # the other MPI ranks write nothing
        yield
        return
    try:
        _HELD.add(key)
        try:
            yield
        finally:
            _HELD.discard(key)
            os.ftruncate(fd, 0)
    finally:
        os.close(fd)


def _lock(out_dir: str) -> int:
    fd = os.open(os.path.join(out_dir, LOCK), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        other = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise ArgumentError("{path} is in use by another command (pid {pid}); wait for it or choose another {out}",
                            "out", path=out_dir, pid=other) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd


@contextlib.contextmanager
def writing(out: str):
    """Hold ``out``'s lock (``run_lock``) while a command computes and writes its results there:
    a second command into it is refused at once. ``out`` is made if it is missing, and removed
    again if the command wrote nothing into it (a refusal, a failure)."""
    made = not os.path.isdir(out)
    if made:
        ranks.on_root(os.makedirs, out, exist_ok=True)
    try:
        with run_lock(out):
            yield
    finally:
        if made and ranks.is_root() and os.path.isdir(out) and set(os.listdir(out)) <= {LOCK}:
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(out, LOCK))
                os.rmdir(out)
