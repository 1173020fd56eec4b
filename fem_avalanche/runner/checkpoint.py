"""The checkpoint format: what checkpoint.npz holds, its version, the upgrade of older ones.

A checkpoint is one ``.npz`` archive of named arrays (no pickles), written atomically at every
output time and when a run stops. Each part of a run that keeps state between steps writes its
arrays with ``save()`` and takes them back with ``restore(...)``; ``write`` adds the format's own
(``format_version``, ``stopped``), ``read`` checks the whole and takes an older checkpoint to the
current version (``upgrade``). The arrays, by part, are listed in docs/architecture.md.

Numbering: every array named in ``LAYOUT`` is indexed along one axis by a global number (of a
dof, a mesh node or a cell, as the whole mesh numbers them); all other arrays are the same for the
whole run. A run on a distributed mesh writes each rank's own entries, with their global numbers,
to a piece of its own (``checkpoint_STEP_pRRRR.npz``: ``natural``, the owned dofs' numbers, and
``states``, their h's then their A's, with the arrays in ``PER_RANK``), and checkpoint.npz, the
rest, names the pieces (``pieces``, ``piece_step``, ``dofs``). ``read`` gives back the states in
the whole mesh's numbering, or only the dofs a rank holds, from any number of pieces: a run
continues on any number of ranks, and no rank reads more than one piece at a time.
"""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..errors import InputError
from ..files import CHECKPOINT, CHECKPOINT_PIECE, atomic_piece, atomic_write, record_files

VERSION = 2  # version 1: the checkpoints written before the version was (no ``format_version``)

# the arrays indexed by a global number: (axis, what numbers it); states' columns are h's dofs, then A's
LAYOUT = {"states": (1, "dof2"), "mesh_p": (1, "node"), "mesh_t": (1, "cell")}

# a distributed mesh's arrays that belong to one rank: in its piece, not in checkpoint.npz
PER_RANK = ("pc_petsc_own", "pc_petsc_own_key")

# what every checkpoint of every version holds (a file without them is not a checkpoint of ours)
REQUIRED = ("times", "states", "dt_next", "steps", "rejected", "error", "front", "entry_t", "entry_file",
            "mass0", "wall")

# version 1 -> 2: the arrays a version-1 checkpoint may lack (it was written before they were), and
# the value each then had; those of the adaptive mesh only where the checkpoint has a mesh
ADDED_IN_2 = dict(newton_ratio=np.inf, ratio_age=0, edge=np.zeros(0), discharge=np.zeros(2), stopped=False)
ADDED_IN_2_ADAPTIVE = dict(adapt_keep=np.zeros((3, 0)), adapt_since=0, adapt_pending=False)


def path_of(out_dir: str) -> str:
    return os.path.join(out_dir, CHECKPOINT)


def _saver(arrays: dict):
    def save(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return save


def piece_name(step: int, rank: int) -> str:
    return f"checkpoint_{step}_p{rank:04d}.npz"


def write(out_dir: str, arrays: dict, stopped: bool = False, part=None) -> None:
    """DIR/checkpoint.npz of the parts' ``arrays``, at this version; ``stopped``: the run ends
    between output times (a signal, a failure), so that ``doctor`` says so. ``part``: a distributed
    mesh's ``Part`` (every rank calls this; the states are this rank's local dofs), each rank's
    entries then in its piece."""
    full: dict[str, Any] = dict(arrays, format_version=VERSION, stopped=stopped)
    if part is None:
        atomic_write(path_of(out_dir), _saver(full))
        return
    states, k, n = full.pop("states"), part.owned, part.n
    mine = {key: full.pop(key) for key in PER_RANK if key in full}
    size, rank, step = part.comm.getSize(), part.comm.getRank(), int(full["steps"])
    names = [piece_name(step, r) for r in range(size)]
    record_files(out_dir, names)
    part.mpi.Barrier()  # every piece listed in the manifest before one is written
    atomic_piece(os.path.join(out_dir, names[rank]), _saver(dict(
        mine, natural=part.natural[:k], states=np.concatenate([states[:, :k], states[:, n:n + k]], axis=1))))
    part.mpi.Barrier()  # every piece whole before checkpoint.npz names them
    full.update(pieces=size, piece_step=step, dofs=part.total)
    atomic_write(path_of(out_dir), _saver(full))
    if rank == 0:  # the pieces of earlier checkpoints (of any rank count) go once the new one is whole
        for name in os.listdir(out_dir):
            if CHECKPOINT_PIECE.fullmatch(name) and name not in names:
                os.unlink(os.path.join(out_dir, name))
    part.mpi.Barrier()


def _load(path: str) -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputError(f"{path}: missing, but the checkpoint names it; continue from another or start a new"
                         " run") from None
    except Exception as exc:  # truncated, empty, not a zip, or object arrays: all mean "not ours"
        raise InputError(f"{path}: not a readable checkpoint of fem-avalanche ({type(exc).__name__})") from None


def _gather_states(out_dir: str, ck: dict, part) -> dict:
    """The states from the pieces: of the whole mesh's dofs (``part`` None), or of a rank's local
    dofs (its ``Part``), and, on as many ranks as wrote them, that rank's ``PER_RANK`` arrays."""
    pieces, step, total = int(ck["pieces"]), int(ck["piece_step"]), int(ck["dofs"])
    path = path_of(out_dir)
    if part is not None and part.total != total:
        raise InputError(f"{path} has {total} dofs, this mesh {part.total}: not this run's")
    want = np.arange(total) if part is None else part.natural
    where = np.full(total, -1, np.int64)
    where[want] = np.arange(len(want))
    states, found, k = None, np.zeros(len(want), bool), len(ck["times"])
    for r in range(pieces):
        name = os.path.join(out_dir, piece_name(step, r))
        piece = _load(name)
        natural, values = piece.get("natural"), piece.get("states")
        if natural is None or values is None or values.shape != (k, 2 * len(natural)) or \
                (len(natural) and (natural.min() < 0 or natural.max() >= total)):
            raise InputError(f"{name}: not a piece of this checkpoint; continue from another or start a new run")
        if states is None:
            states = np.full((k, 2 * len(want)), np.nan)
        at = where[natural]
        hit = at >= 0
        m = len(natural)
        states[:, at[hit]] = values[:, :m][:, hit]
        states[:, len(want) + at[hit]] = values[:, m:][:, hit]
        found[at[hit]] = True
        if part is not None and pieces == part.comm.getSize() and r == part.comm.getRank():
            ck.update({key: piece[key] for key in PER_RANK if key in piece})
    if states is None or not found.all():
        raise InputError(f"{path}: its pieces do not hold every dof; continue from another or start a new run")
    ck["states"] = states
    return ck


def manifest(out_dir: str) -> dict:
    """The arrays of DIR/checkpoint.npz as they are (a distributed mesh's states stay in their
    pieces): what a distributed adaptive run needs to make its mesh again before ``read``."""
    path = path_of(out_dir)
    if not os.path.isfile(path):
        raise InputError(f"no checkpoint to restart from: {path}")
    return _load(path)


def read(out_dir: str, part=None) -> dict:
    """The arrays of DIR/checkpoint.npz, upgraded to this version and checked (``check``); an
    InputError naming the file (and the array at fault) if it is not a whole, sound one. The
    states are the whole mesh's, or with ``part`` (a distributed mesh's ``Part``) those of the
    rank's local dofs, whether the checkpoint has pieces or not."""
    path = path_of(out_dir)
    if not os.path.isfile(path):
        raise InputError(f"no checkpoint to restart from: {path}")
    ck = _load(path)
    if "pieces" in ck and "states" not in ck and "times" in ck:
        ck = _gather_states(out_dir, ck, part)
    elif part is not None and "states" in ck:  # a whole checkpoint, read by a rank of a distributed mesh
        states, N = ck["states"], ck["states"].shape[1] // 2 if ck["states"].ndim == 2 else -1
        if N != part.total:
            raise InputError(f"{path} has {max(N, 0)} dofs, this mesh {part.total}: not this run's")
        ck["states"] = np.concatenate([states[:, part.natural], states[:, N + part.natural]], axis=1)
    missing = [k for k in REQUIRED if k not in ck]
    if missing:
        raise InputError(f"{path}: not a checkpoint of fem-avalanche (missing {', '.join(missing)})")
    ck = upgrade(ck, path)
    check(ck, path)
    return ck


def recognised(out_dir: str) -> bool:
    """Whether DIR/checkpoint.npz reads as a whole, sound checkpoint of fem-avalanche."""
    try:
        read(out_dir)
    except InputError:
        return False
    return True


def upgrade(ck: dict, path: str = CHECKPOINT) -> dict:
    """The arrays of a checkpoint of any earlier version, as this version writes them (a newer
    version than this code reads is refused)."""
    version = int(ck.get("format_version", 1))
    if version > VERSION:
        raise InputError(f"{path}: written by a newer fem-avalanche (checkpoint format {version}; this one reads"
                         f" up to {VERSION})")
    out = dict(ck)
    if version < 2:
        added = dict(ADDED_IN_2, **(ADDED_IN_2_ADAPTIVE if "mesh_p" in ck else {}))
        out.update({k: np.asarray(v) for k, v in added.items() if k not in ck})
    out["format_version"] = np.asarray(VERSION)
    return out


def _require(ok: bool, path: str, name: str, what: str) -> None:
    if not ok:
        raise InputError(f"{path}: {name} {what}: not a sound checkpoint; continue from another or start a new run")


def check(ck: dict, path: str = CHECKPOINT) -> None:
    """The state's soundness: times and states agree, are finite and increase; h >= 0; the next
    step and the counters are positive; an adaptive mesh's arrays are whole numbers in range."""
    times, states = ck["times"], ck["states"]
    _require(states.ndim == 2 and times.ndim == 1 and len(times) == len(states) and 1 <= len(times) <= 3
             and states.shape[1] % 2 == 0, path, "times and states", "do not match")
    _require(bool(np.all(np.isfinite(times))) and bool(np.all(np.diff(times) > 0)), path, "times",
             "are not finite and increasing")
    _require(bool(np.all(np.isfinite(states))), path, "states", "are not finite")
    n = states.shape[1] // 2
    _require(bool(np.all(states[:, :n] >= 0.0)), path, "states", "hold a negative h")
    dt = float(ck["dt_next"])
    _require(np.isfinite(dt) and dt > 0, path, "dt_next", f"= {dt:g} is not a positive step")
    for name in ("steps", "rejected", "ratio_age"):
        v = ck[name]
        _require(v.shape == () and np.issubdtype(v.dtype, np.integer) and int(v) >= 0, path, name,
                 "is not a count")
    _require(int(ck["steps"]) >= len(times) - 1, path, "steps", f"= {int(ck['steps'])} is fewer than the"
             f" {len(times) - 1} steps its times span")
    if "mesh_p" in ck:
        p, t = ck["mesh_p"], ck["mesh_t"]
        _require(p.ndim == 2 and p.shape[0] == 2 and bool(np.all(np.isfinite(p))), path, "mesh_p",
                 "is not a finite (2, nodes) array")
        _require(t.ndim == 2 and t.shape[0] == 3 and np.issubdtype(t.dtype, np.integer)
                 and (t.size == 0 or (t.min() >= 0 and t.max() < p.shape[1])), path, "mesh_t",
                 "is not a (3, cells) array of its nodes")
