"""Run output: a ParaView time series (PVD index of VTU files), diagnostics.csv, checkpoints.

Every file is written to a temporary name in the same directory and renamed into place, so a
crash never leaves a half-written file, and the PVD index is rewritten after each VTU so that a
running (or crashed) run still opens in ParaView. Fields are point data on the unfolded mesh:
periodic images carry the value of their dof.
"""
from __future__ import annotations

import csv
import os
import tempfile
from xml.sax.saxutils import quoteattr

import numpy as np

from .mesh import Domain

CHECKPOINT = "checkpoint.npz"
FRONT = "front.npz"
DIAGNOSTICS = "diagnostics.csv"
PVD = "fields.pvd"


def atomic_write(path: str, write) -> None:
    """Call write(tmp_path), then rename tmp_path to path."""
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


def _cell(v) -> str:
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
    atomic_text(path, "".join(",".join(_cell(v) for v in line) + "\n"
                              for line in [columns] + [[r[c] for c in columns] for r in rows]))


def write_json(path: str, data: dict) -> None:
    import json
    atomic_text(path, json.dumps(data, indent=2) + "\n")


class SeriesWriter:
    """fields_NNNNNN.vtu files with point data h and A, indexed by fields.pvd."""

    def __init__(self, out_dir: str, domain: Domain, entries: list | None = None):
        import meshio

        self.out_dir, self.domain = out_dir, domain
        self.entries = list(entries or [])  # (t, filename)
        p = domain.mesh.p
        self._mesh = meshio.Mesh(np.vstack([p, np.zeros(p.shape[1])]).T,
                                 [("triangle", domain.mesh.t.T.astype(np.int64))])

    def write(self, t: float, u: np.ndarray, extra: dict | None = None) -> str:
        import meshio

        n, dof = self.domain.ndof, self.domain.dof
        name = f"fields_{len(self.entries):06d}.vtu"
        self._mesh.point_data = {"h": u[:n][dof], "A": u[n:][dof], **(extra or {})}
        self._mesh.field_data = {"TIME": np.array([t])}
        atomic_write(os.path.join(self.out_dir, name),
                     lambda tmp: meshio.write(tmp, self._mesh, file_format="vtu"))
        self.entries.append((float(t), name))
        self._write_index()
        return name

    def _write_index(self):
        rows = "\n".join(f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(f)}/>'
                         for t, f in self.entries)
        atomic_text(os.path.join(self.out_dir, PVD),
                    '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                    f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n")


class DiagnosticsLog:
    """One CSV row per accepted step; on restart, rows past the checkpoint are dropped."""

    def __init__(self, path: str, columns: list, keep_rows: int | None = None):
        self.path, self.columns = path, columns
        if keep_rows is None or not os.path.exists(path):
            atomic_text(path, ",".join(columns) + "\n")
        else:
            with open(path) as f:
                lines = f.readlines()
            atomic_text(path, "".join(lines[: keep_rows + 1]))
        self._file = open(path, "a", newline="")
        self._csv = csv.writer(self._file)

    def append(self, row: dict):
        self._csv.writerow([_cell(row[c]) for c in self.columns])
        self._file.flush()

    def close(self):
        self._file.close()


def read_diagnostics(path: str) -> dict:
    """diagnostics.csv as a dict of float arrays."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {k: np.atleast_1d(data[k]) for k in data.dtype.names}


def save_checkpoint(out_dir: str, **arrays) -> None:
    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    atomic_write(os.path.join(out_dir, CHECKPOINT), write)


def load_checkpoint(out_dir: str) -> dict:
    path = os.path.join(out_dir, CHECKPOINT)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no checkpoint to restart from: {path}")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def save_front(out_dir: str, t, y, x0) -> None:
    """front.npz: t (nt,), y (lines,), x0 (nt, lines), the leading edge at every accepted step."""
    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, t=np.asarray(t, float), y=np.asarray(y, float),
                     x0=np.asarray(x0, float).reshape(len(t), len(y)))
    atomic_write(os.path.join(out_dir, FRONT), write)


def load_front(out_dir: str) -> dict:
    with np.load(os.path.join(out_dir, FRONT), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
