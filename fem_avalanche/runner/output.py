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
from typing import Any
from xml.sax.saxutils import quoteattr

import meshio
import numpy as np

from .. import ranks
from ..errors import InputError
from ..files import FRONT, PVD, atomic_piece, atomic_text, atomic_write, csv_cell, record_files
from ..meshing.domain import Domain, read_quietly


class SeriesWriter:
    """fields_NNNNNN.vtu files with point data h and A, indexed by fields.pvd. On a distributed
    mesh each rank writes the piece of its own cells, fields_NNNNNN_pRRRR.vtu (point data
    ``node`` and cell data ``cell``: the whole mesh's numbers), and fields_NNNNNN.pvtu, which
    the index lists, names the pieces: ParaView opens the series as one, and ``read_frame``
    merges the pieces into the whole mesh."""

    def __init__(self, out_dir: str, domain: Domain, entries: list | None = None):
        self.out_dir = out_dir
        self.entries = list(entries or [])  # (t, filename)
        self.use(domain)

    def use(self, domain: Any) -> None:
        """Write the next frames on this mesh (a ``Domain``, or a distributed mesh's ``LocalDomain``,
        which numbers its nodes and cells in the whole mesh; an adaptive run's mesh changes, and the
        PVD index does not mind)."""

        self.domain = domain
        mesh = domain.mesh
        self.part = part = getattr(domain, "part", None)
        t, self._nodes = mesh.t, None
        cell_data = {}
        if part is not None:  # the owned cells, on their nodes
            t = t[:, part.cells]
            self._nodes = np.unique(t)
            local = np.full(mesh.p.shape[1], -1, np.int64)
            local[self._nodes] = np.arange(len(self._nodes))
            t = local[t]
            cell_data = {"cell": [domain.cell_natural[part.cells].astype(np.int64)]}
        p = mesh.p if self._nodes is None else mesh.p[:, self._nodes]
        self._mesh = meshio.Mesh(np.vstack([p, np.zeros(p.shape[1])]).T, [("triangle", t.T.astype(np.int64))],
                                 cell_data=cell_data)
        self.suffix = ".vtu" if part is None else ".pvtu"

    def write(self, t: float, u: np.ndarray, extra: dict | None = None) -> str:
        name = f"fields_{len(self.entries):06d}{self.suffix}"
        self.write_single(os.path.join(self.out_dir, name), u, extra, t)
        self.entries.append((float(t), name))
        self._write_index()
        return name

    def _pieces(self, name: str) -> list[str]:
        if self.part is None:
            return []
        stem = name[: -len(self.suffix)]
        return [f"{stem}_p{r:04d}.vtu" for r in range(self.part.comm.getSize())]

    def write_single(self, path: str, u: np.ndarray, extra: dict | None = None, t: float | None = None) -> None:
        """One VTU of the state u, outside the series unless ``write`` indexes it (on a
        distributed mesh: a PVTU at ``path`` and its pieces beside it)."""

        n, dof = self.domain.ndof, self.domain.dof
        data = {"h": u[:n][dof], "A": u[n:][dof], **(extra or {})}
        self._mesh.field_data = {"TIME": np.array([np.nan if t is None else t])}
        folder, name = os.path.split(path)
        pieces = self._pieces(name)
        record_files(folder, [name, *pieces])  # listed before they exist: a run's --force removes them
        if self.part is None:
            self._mesh.point_data = data
            atomic_write(path, lambda tmp: meshio.write(tmp, self._mesh, file_format="vtu"))
            return
        nodes = self._nodes
        self._mesh.point_data = {**{k: np.asarray(v)[nodes] for k, v in data.items()},
                                 "node": self.domain.node_natural[nodes].astype(np.int64)}
        self.part.mpi.Barrier()  # every piece listed before one is written
        rank = self.part.comm.getRank()
        atomic_piece(os.path.join(folder, pieces[rank]),
                     lambda tmp: meshio.write(tmp, self._mesh, file_format="vtu"))
        self.part.mpi.Barrier()  # every piece whole before the PVTU names it
        atomic_text(path, _pvtu(pieces, self._mesh))

    def _write_index(self):
        rows = "\n".join(f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(f)}/>'
                         for t, f in self.entries)
        atomic_text(os.path.join(self.out_dir, PVD),
                    '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                    f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n")


_VTK_TYPES = {"f8": "Float64", "f4": "Float32", "i8": "Int64", "i4": "Int32"}


def _pvtu(pieces: list[str], mesh: meshio.Mesh) -> str:
    """The PVTU that makes one data set of the pieces (their arrays as meshio writes them)."""
    def arrays(data):
        return "".join(f'      <PDataArray type="{_VTK_TYPES[np.asarray(v).dtype.str[1:]]}" Name={quoteattr(k)}'
                       f' NumberOfComponents="{1 if np.ndim(v) == 1 else np.shape(v)[1]}"/>\n'
                       for k, v in data.items())
    cells = {k: v[0] for k, v in mesh.cell_data.items()}
    source = "".join(f"    <Piece Source={quoteattr(p)}/>\n" for p in pieces)
    return ('<?xml version="1.0"?>\n<VTKFile type="PUnstructuredGrid" version="0.1" byte_order="LittleEndian">\n'
            '  <PUnstructuredGrid GhostLevel="0">\n'
            f"    <PPointData>\n{arrays(mesh.point_data)}    </PPointData>\n"
            f"    <PCellData>\n{arrays(cells)}    </PCellData>\n"
            '    <PPoints>\n      <PDataArray type="Float64" NumberOfComponents="3"/>\n    </PPoints>\n'
            f"{source}  </PUnstructuredGrid>\n</VTKFile>\n")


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
    """A frame of a run (meshio.Mesh with point data h and A): a VTU file, or a PVTU whose pieces
    are merged into the whole mesh (its nodes and cells in the whole mesh's order); an InputError
    naming the file if it is missing or unreadable (meshio exits the interpreter on some corrupt
    files)."""

    if not os.path.isfile(path):
        raise InputError(f"{path}: missing (listed in the run's fields.pvd)")
    if path.endswith(".pvtu"):
        return _merged(path)
    try:
        m = read_quietly(path)
    except (Exception, SystemExit) as exc:
        raise InputError(f"{path}: not a readable VTU file ({type(exc).__name__}: {exc})") from None
    if not {"h", "A"} <= set(m.point_data):
        raise InputError(f"{path}: no point data h and A (not a frame of fem-avalanche)")
    return m


def _merged(path: str):
    """The pieces of a distributed mesh's PVTU as one mesh, by their ``node`` and ``cell`` numbers."""
    try:
        sources = [d.get("Source", "") for d in ET.parse(path).getroot().iter("Piece")]
    except ET.ParseError as exc:
        raise InputError(f"{path}: not a readable PVTU file ({exc})") from None
    if not sources:
        raise InputError(f"{path}: names no pieces")
    pieces = [read_frame(os.path.join(os.path.dirname(path), s)) for s in sources]
    for s, m in zip(sources, pieces):
        if "node" not in m.point_data or "cell" not in m.cell_data:
            raise InputError(f"{os.path.join(os.path.dirname(path), s)}: no node and cell numbers (not a piece"
                             " of a fem-avalanche frame)")
    nodes = np.concatenate([np.asarray(m.point_data["node"], np.int64) for m in pieces])
    cells = np.concatenate([np.asarray(m.cell_data["cell"][0], np.int64) for m in pieces])
    n, ne = int(nodes.max()) + 1, int(cells.max()) + 1
    points, t = np.zeros((n, 3)), np.zeros((ne, 3), np.int64)
    data = {k: np.zeros(n) for k in pieces[0].point_data if k != "node"}
    for m in pieces:
        ids = np.asarray(m.point_data["node"], np.int64)
        points[ids] = m.points
        for k in data:
            data[k][ids] = m.point_data[k]
        t[np.asarray(m.cell_data["cell"][0], np.int64)] = ids[m.cells_dict["triangle"]]
    return meshio.Mesh(points, [("triangle", t)], point_data=data, field_data=pieces[0].field_data)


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
