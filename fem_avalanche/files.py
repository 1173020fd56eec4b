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
import uuid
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
STOPPED_PIECES = "stopped.pvtu"  # the same, of a distributed mesh (its pieces: stopped_pRRRR.vtu)
LOCK = ".fem-avalanche.lock"
MANIFEST = ".fem-avalanche-run.json"  # the run's identity and every file it (or render) wrote
FRAME = re.compile(r"fields_\d{6}(\.vtu|\.pvtu|_p\d{4}\.vtu)")  # a frame, or a distributed one and its pieces
CHECKPOINT_PIECE = re.compile(r"checkpoint_\d+_p\d{4}\.npz")  # a distributed mesh's rank pieces
FRONT_FRAMES = ("front_frames.csv", "front_frames.npz")  # analyze's record of the frames
RANKS = "ranks.csv"  # per MPI rank of a distributed mesh: its nodes, ghosts, exchange and peak memory
RUN_FILES = (PVD, DIAGNOSTICS, CONFIG, CHECKPOINT, FRONT, STOPPED, STOPPED_PIECES, ADAPTATIONS, RANKS,
             # what analyze/render derived from an old run would be stale
             *FRONT_FRAMES, "front.png", "h.gif")


def atomic_write(path: str, write) -> None:
    """Call write(tmp_path), then rename tmp_path to path (on MPI rank 0 only: ranks.py)."""
    write_together({path: write})


def atomic_piece(path: str, write) -> None:
    """``atomic_write`` of a file that this MPI rank writes itself (its piece of a distributed mesh's
    frame or checkpoint), on every rank."""
    write_together({path: write}, every_rank=True)


def write_together(writes: dict, every_rank: bool = False) -> None:
    """Files as one unit, all or none: each ``write(tmp_path)`` of {path: write} into a temporary
    file beside its path, and only once all are whole (a full disk fails one) each renamed into
    place; on a failure the temporary files go and the old files stay. On MPI rank 0 only, unless
    ``every_rank`` (each rank its own files)."""
    if not (every_rank or ranks.is_root()):
        return
    temps: dict[str, str] = {}
    try:
        for path, write in writes.items():
            fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), prefix=".tmp-",
                                       suffix=os.path.basename(path))
            os.close(fd)
            temps[path] = tmp
            write(tmp)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; results are ordinary files
        for path, tmp in temps.items():
            os.replace(tmp, path)
    except BaseException:
        for tmp in temps.values():
            if os.path.exists(tmp):
                os.unlink(tmp)
        raise


def _text_writer(text: str):
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    return write


def atomic_text(path: str, text: str) -> None:
    atomic_write(path, _text_writer(text))


def write_texts(texts: dict) -> None:
    """{path: text} written as one unit (``write_together``)."""
    write_together({path: _text_writer(text) for path, text in texts.items()})


def csv_cell(v) -> str:
    """A CSV cell: strings as they are, integers exactly, floats to round-trip precision."""
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def csv_text(rows, columns=None) -> str:
    """Rows (dicts) as CSV text; ``columns`` default to the first row's keys."""
    rows = list(rows)
    columns = list(columns or (rows[0] if rows else []))
    text = io.StringIO()
    w = csv.writer(text, lineterminator="\n")  # quotes a cell with a comma (a message)
    w.writerow(columns)
    w.writerows([csv_cell(r[c]) for c in columns] for r in rows)
    return text.getvalue()


def json_text(data: dict) -> str:
    return json.dumps(data, indent=2) + "\n"


def write_csv(path: str, rows, columns=None) -> None:
    """Rows (dicts) as CSV, atomically (``csv_text``)."""
    atomic_text(path, csv_text(rows, columns))


def write_json(path: str, data: dict) -> None:
    atomic_text(path, json_text(data))


def prepare_out(out: str, restart: bool, overwrite: bool, names, series: bool = False, remove: bool = True,
                recognised=None) -> None:
    """The output-directory rule: refuse a non-empty ``out`` unless ``restart`` (then it must hold a
    checkpoint) or ``overwrite``, and that only where ``out`` holds results of the same kind, else
    a folder of other files would be written into. For a run's ``series`` that is a run's manifest
    (``MANIFEST``: the files the run wrote), or, for a run from before manifests, a checkpoint that
    ``recognised(out)`` reads as one of ours; for the others the first of ``names``. With ``remove``,
    overwrite then removes what the run there wrote (``names`` for the others), and nothing else; a
    file that is not the old run's but that the new one would write is refused, named. Without
    ``remove`` nothing is removed (results written whole, atomically, replace the old ones only once
    they exist). Call it only once the new input is checked."""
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
    if series:
        stale = _run_files(out, present, names, recognised)
    else:
        if not os.path.exists(os.path.join(out, tuple(names)[0])):
            raise ArgumentError("output directory {path} holds files but no earlier results of this kind ({m}):"
                                " {overwrite} replaces results only; choose another directory", "overwrite",
                                path=out, m=tuple(names)[0])
        stale = set(names)
    if not remove or not ranks.is_root():
        return
    for name in present:  # only what the command wrote; anything else stays
        if name in stale:
            os.unlink(os.path.join(out, name))


def _run_files(out: str, present: list, names, recognised) -> set:
    """The files the run in ``out`` wrote (an ArgumentError if ``out`` holds no run of ours, or a
    file of someone else's that a new run would write over)."""
    record = read_manifest(out)
    if record is not None:
        ours = set(record["files"]) | {MANIFEST}
    elif recognised is not None and os.path.exists(os.path.join(out, CHECKPOINT)) and recognised(out):
        ours = set(names) | set(listed_frames(out)) | {n for n in present if re.fullmatch(r"h_t[-+.0-9e]+\.png", n)}
    else:
        raise ArgumentError("output directory {path} holds files but no run of fem-avalanche (no {m} and no"
                            " checkpoint of one): {overwrite} replaces a run's results only; choose another"
                            " directory", "overwrite", path=out, m=MANIFEST)
    clash = sorted(n for n in present if n not in ours and (n in names or FRAME.fullmatch(n)))
    if clash:
        raise ArgumentError("{path}: {f} is not a file of the run there, and a new run would write it; move it or"
                            " choose another directory", "overwrite", path=out, f=clash[0])
    return ours


def read_manifest(out: str) -> dict | None:
    """DIR's run manifest, if it is a whole one of fem-avalanche's."""
    try:
        with open(os.path.join(out, MANIFEST)) as f:
            record = json.load(f)
    except (OSError, ValueError):
        return None
    ok = (isinstance(record, dict) and record.get("program") == "fem-avalanche" and isinstance(record.get("run"), str)
          and isinstance(record.get("files"), list) and all(isinstance(n, str) for n in record["files"]))
    return record if ok else None


def start_manifest(out: str, files) -> None:
    """A new run's manifest in DIR: its identity, and the files it will write (``record_files``
    adds each further one before it is written); a restart's keeps its identity."""
    old = read_manifest(out)
    run = old["run"] if old is not None else uuid.uuid4().hex
    write_json(os.path.join(out, MANIFEST), dict(program="fem-avalanche", run=run,
                                                  files=sorted(set(files) | set(old["files"] if old else ()))))


def record_files(out: str, names) -> None:
    """Add ``names`` to DIR's run manifest (before they are written: a crash leaves none unlisted);
    nothing where DIR has none (a run from before manifests)."""
    record = read_manifest(out)
    if record is not None and not set(names) <= set(record["files"]):
        record["files"] = sorted(set(record["files"]) | set(names))
        write_json(os.path.join(out, MANIFEST), record)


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
