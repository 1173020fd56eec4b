"""Pictures and offline analysis of a finished (or running) run directory.

* ``analyze_run(run_dir)``: the front analysis (``analysis.FrontAnalysis``) of every saved frame of
  fields.pvd, written to ``front_frames.csv`` and ``front_frames.npz``.
* ``frames(run_dir, times)``: grey-coded h (white = thick) like the paper's Fig. 3, with pyvista
  off-screen, one PNG per requested time (the nearest saved frame); ``animation`` makes a GIF.
* ``front_plots(run_dir)``: matplotlib plots from front.npz and diagnostics.csv: x0(y) at a few
  times, rms of x0 on a log axis with the fitted exponential rate, and the dominant wavelength
  over time (coarsening).
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from ..config import loader as config_mod
from ..errors import InputError
from ..files import atomic_write, write_csv
from ..runner.analysis import fit_slope
from ..runner.output import FRONT, PVD, load_front, read_frame

FRAME_COLUMNS = ["t", "x0_mean", "x0_rms", "x0_q_dominant", "fingers", "m_mean", "m_rms"]


def series(run_dir: str) -> list[tuple[float, str]]:
    """(t, path) of every frame listed in fields.pvd."""
    path = os.path.join(run_dir, PVD)
    if not os.path.exists(path):
        raise InputError(f"no {PVD} in {run_dir}: not a run directory")
    try:
        entries = [(float(d.get("timestep")), os.path.join(run_dir, d.get("file")))
                   for d in ET.parse(path).getroot().iter("DataSet")]
    except (ET.ParseError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: not a readable PVD index ({exc})") from None
    if not entries:
        raise InputError(f"{path}: lists no frames")
    return entries


def _run_config(run_dir: str):
    return config_mod.load(os.path.join(run_dir, "config.toml"))


def analyze_run(run_dir: str, threshold: float | None = None, field: str | None = None) -> dict:
    """Front analysis of each saved frame; writes front_frames.csv and front_frames.npz."""
    from ..meshing.adapt import Adapter, base_domain
    from ..meshing.domain import from_settings
    from ..runner.analysis import FrontAnalysis

    cfg = _run_config(run_dir)
    a = cfg.analysis
    h0 = cfg.initial.h0
    threshold, field = threshold or a.front_threshold, field or a.front_field
    fa, spacing, lines = None, None, a.lines or None
    if cfg.adapt.enabled:  # each frame on its own mesh; lines and spacing as in the run
        adapter = Adapter(base_domain(cfg.mesh, cfg.adapt), cfg.adapt)
        lines = lines or FrontAnalysis.default_lines(adapter.base)
        spacing = 0.5 * adapter.dx_fine
    else:
        fa = FrontAnalysis(from_settings(cfg.mesh), threshold, field, h0, lines)
    rows, x0s, nodes = [], [], -1
    for t, path in series(run_dir):
        m = read_frame(path)
        if cfg.adapt.enabled and nodes != len(m.points):
            dom = adapter.domain_of(m.points[:, :2].T, m.cells_dict["triangle"].T)
            previous = fa.previous if fa is not None else None
            fa = FrontAnalysis(dom, threshold, field, h0, lines, spacing)
            fa.previous, nodes = previous, len(m.points)
        row, x0 = fa.observe(m.point_data["h"], m.point_data["A"], h0)
        rows.append(dict(t=t, **row))
        x0s.append(x0)
    write_csv(os.path.join(run_dir, "front_frames.csv"), rows, FRAME_COLUMNS)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, t=np.array([r["t"] for r in rows]), y=fa.y, x0=np.array(x0s))
    atomic_write(os.path.join(run_dir, "front_frames.npz"), write)
    return dict(rows=rows, y=fa.y, x0=np.array(x0s))


def _nearest(entries, t):
    return min(entries, key=lambda e: abs(e[0] - t))


def frames(run_dir: str, times, out_dir: str | None = None, size=(900, 700)) -> list[str]:
    """PNG of h (grey, white = large) at the saved frames nearest to ``times``."""
    import pyvista as pv

    out_dir = out_dir or run_dir
    entries = series(run_dir)
    lo, hi = _h_range(entries)
    written = []
    for t in times:
        tf, path = _nearest(entries, t)
        read_frame(path)  # a clear error for a missing or corrupt frame
        grid = pv.read(path)
        pl = pv.Plotter(off_screen=True, window_size=size)
        pl.set_background("#202020")
        pl.add_mesh(grid, scalars="h", cmap="gray", clim=(lo, hi), show_scalar_bar=True,
                    scalar_bar_args=dict(title="h"))
        pl.view_xy()
        pl.add_text(f"t = {tf:g}", font_size=12, color="red")
        name = os.path.join(out_dir, f"h_t{tf:g}.png")
        atomic_write(name, lambda tmp: pl.screenshot(tmp))  # tmp keeps the .png ending
        pl.close()
        written.append(name)
    return written


def _h_range(entries):
    first = read_frame(entries[0][1]).point_data["h"]
    last = read_frame(entries[-1][1]).point_data["h"]
    return float(min(first.min(), last.min())), float(max(first.max(), last.max()))


def animation(run_dir: str, path: str | None = None, size=(800, 600), fps: int = 8) -> str:
    """A GIF of h over all saved frames."""
    import pyvista as pv

    entries = series(run_dir)
    for _, f in entries:
        read_frame(f)  # every frame whole before the GIF is begun
    lo, hi = _h_range(entries)
    path = path or os.path.join(run_dir, "h.gif")

    def write(tmp):
        pl = pv.Plotter(off_screen=True, window_size=size)
        pl.set_background("#202020")
        pl.open_gif(tmp, fps=fps)  # tmp keeps the .gif ending
        for t, f in entries:
            pl.clear()
            pl.add_mesh(pv.read(f), scalars="h", cmap="gray", clim=(lo, hi), show_scalar_bar=False)
            pl.view_xy()
            pl.add_text(f"t = {t:g}", font_size=12, color="red")
            pl.write_frame()
        pl.close()
    atomic_write(path, write)
    return path


def front_plots(run_dir: str, out_dir: str | None = None, curves: int = 6) -> dict:
    """front.png: x0(y) at a few times, rms(t) (log) with the fitted rate, dominant wavelength vs t."""
    from ..runner.output import read_diagnostics
    from ..viz import plots

    fr = load_front(run_dir) if os.path.exists(os.path.join(run_dir, FRONT)) else None
    d = read_diagnostics(os.path.join(run_dir, "diagnostics.csv"))
    rate = fit_slope(d["t"], d["x0_rms"], log=True, min_points=3)
    path = plots.front_history(fr, d, rate, os.path.join(out_dir or run_dir, "front.png"), curves)
    return dict(path=path, growth_rate=rate)
