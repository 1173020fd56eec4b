"""Run output: a ParaView time series (PVD index of VTU files), diagnostics.csv, front.npz.

Every file is written to a temporary name in the same directory and renamed into place, so a
crash never leaves a half-written file, and the PVD index is rewritten after each VTU so that a
running (or crashed) run still opens in ParaView. Fields are point data on the unfolded mesh:
periodic images carry the value of their dof.
"""
from __future__ import annotations

import csv
import os
import xml.etree.ElementTree as ET
from xml.sax.saxutils import quoteattr

import meshio
import numpy as np

from .. import ranks
from ..errors import InputError
from ..files import FRONT, PVD, atomic_text, atomic_write, csv_cell, record_files
from ..meshing.domain import Domain, read_quietly


class SeriesWriter:
    """fields_NNNNNN.vtu files with point data h and A, indexed by fields.pvd."""

    def __init__(self, out_dir: str, domain: Domain, entries: list | None = None):
        self.out_dir = out_dir
        self.entries = list(entries or [])  # (t, filename)
        self.use(domain)

    def use(self, domain: Domain) -> None:
        """Write the next frames on this mesh (an adaptive run's mesh changes; the PVD index does not mind)."""

        self.domain, p = domain, domain.mesh.p
        self._mesh = meshio.Mesh(np.vstack([p, np.zeros(p.shape[1])]).T,
                                 [("triangle", domain.mesh.t.T.astype(np.int64))])

    def write(self, t: float, u: np.ndarray, extra: dict | None = None) -> str:
        name = f"fields_{len(self.entries):06d}.vtu"
        record_files(self.out_dir, [name])  # listed before it exists: a run's --force removes it
        self.write_single(os.path.join(self.out_dir, name), u, extra, t)
        self.entries.append((float(t), name))
        self._write_index()
        return name

    def write_single(self, path: str, u: np.ndarray, extra: dict | None = None, t: float | None = None) -> None:
        """One VTU of the state u, outside the series unless ``write`` indexes it."""

        n, dof = self.domain.ndof, self.domain.dof
        self._mesh.point_data = {"h": u[:n][dof], "A": u[n:][dof], **(extra or {})}
        self._mesh.field_data = {"TIME": np.array([np.nan if t is None else t])}
        atomic_write(path, lambda tmp: meshio.write(tmp, self._mesh, file_format="vtu"))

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
        self._file = open(path if ranks.is_root() else os.devnull, "a", newline="")
        self._csv = csv.writer(self._file)

    def append(self, row: dict):
        self._csv.writerow([csv_cell(row[c]) for c in self.columns])
        self._file.flush()

    def close(self):
        self._file.close()


def read_frame(path: str):
    """A VTU frame of a run (meshio.Mesh with point data h and A); an InputError naming the file
    if it is missing or unreadable (meshio exits the interpreter on some corrupt files)."""

    if not os.path.isfile(path):
        raise InputError(f"{path}: missing (listed in the run's fields.pvd)")
    try:
        m = read_quietly(path)
    except (Exception, SystemExit) as exc:
        raise InputError(f"{path}: not a readable VTU file ({type(exc).__name__}: {exc})") from None
    if not {"h", "A"} <= set(m.point_data):
        raise InputError(f"{path}: no point data h and A (not a frame of fem-avalanche)")
    return m


def read_diagnostics(path: str) -> dict:
    """diagnostics.csv as a dict of float arrays."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {k: np.atleast_1d(data[k]) for k in data.dtype.names or ()}


def count_rows(path: str) -> int:
    """Data rows of a CSV file (0 if it is missing)."""
    if not os.path.isfile(path):
        return 0
    with open(path, "rb") as f:
        return max(0, sum(1 for line in f if line.strip()) - 1)


def save_front(out_dir: str, t, y, x0) -> None:
    """front.npz: t (nt,), y (lines,), x0 (nt, lines), the leading edge at every accepted step."""
    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, t=np.asarray(t, float), y=np.asarray(y, float),
                     x0=np.asarray(x0, float).reshape(len(t), len(y)))
    atomic_write(os.path.join(out_dir, FRONT), write)


def load_front(out_dir: str) -> dict:
    """The arrays of DIR/front.npz (t, y, x0); an InputError naming the file if it is not whole."""
    path = os.path.join(out_dir, FRONT)
    try:
        with np.load(path, allow_pickle=False) as z:
            front = {k: z[k] for k in z.files}
    except Exception as exc:  # truncated, not a zip, object arrays: not ours
        raise InputError(f"{path}: not a readable front record of fem-avalanche ({type(exc).__name__});"
                         " restore it or start a new run") from None
    if not {"t", "x0"} <= set(front):
        raise InputError(f"{path}: not a front record of fem-avalanche (no t and x0)")
    return front


def read_series(run_dir: str) -> list[tuple[float, str]]:
    """(t, path) of every frame listed in fields.pvd."""
    path = os.path.join(run_dir, PVD)
    if not os.path.exists(path):
        raise InputError(f"no {PVD} in {run_dir}: not a run directory")
    try:
        entries = [(float(d.get("timestep", "")), os.path.join(run_dir, d.get("file", "")))
                   for d in ET.parse(path).getroot().iter("DataSet")]
    except (ET.ParseError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: not a readable PVD index ({exc})") from None
    if not entries:
        raise InputError(f"{path}: lists no frames")
    return entries
