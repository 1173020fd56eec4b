"""Pictures and offline analysis of a finished (or running) run directory.

* ``analyze(run_dir)``: the front analysis (``analysis.FrontAnalysis``) of every saved frame of
  fields.pvd, written to ``front_frames.csv`` and ``front_frames.npz``.
* ``frames(run_dir, times)``: grey-coded h (white = thick) like the paper's Fig. 3, with pyvista
  off-screen, one PNG per requested time (the nearest saved frame); ``animation`` makes a GIF.
* ``render(run_dir, times)``: those frames and front.png in one call.
* ``front_plots(run_dir)``: matplotlib plots from front.npz and diagnostics.csv: x0(y) at a few
  times, rms of x0 on a log axis with the fitted exponential rate, and the dominant wavelength
  over time (coarsening).
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..arguments import checked
from ..errors import ArgumentError
from ..extras import require
from ..files import DIAGNOSTICS, FRONT, atomic_write, record_files, write_csv
from ..meshing.adapt import Adapter, base_domain
from ..meshing.domain import from_settings
from ..runner.analysis import front_analysis_of, linear_growth_rate
from ..runner.output import load_front, read_diagnostics, read_frame, read_series
from ..runner.runs import load_run
from . import plots
from .paper import draw_h
from .plots import _pyplot

FRAME_COLUMNS = ["t", "x0_mean", "x0_rms", "x0_q_dominant", "fingers", "m_mean", "m_rms"]



@dataclass
class FrontFrames:
    """The front analysis of every saved frame: ``rows`` (``FRAME_COLUMNS``) and x0[k, j], the
    leading edge on line y_j in frame k; ``growth_rate``: of the rms of x0, fitted over the second
    half (nan without growth).

    Attributes
    ----------
    rows : list of dict
        A row per frame (``FRAME_COLUMNS``).
    y : ndarray
        The lines' y, (lines,).
    x0 : ndarray
        The leading edge, (frames, lines).
    growth_rate : float
        Of the rms of x0.
    """
    rows: list[dict]
    y: np.ndarray
    x0: np.ndarray
    growth_rate: float


@checked
def analyze(run_dir: str, threshold: float | None = None, field: str | None = None) -> FrontFrames:
    """Front analysis of each saved frame of a run (each on its own mesh if the run adapted it).

    Parameters
    ----------
    run_dir : a run directory (finished, stopped or running).
    threshold, field : the front's level and field ("A", or "h" for h - h0); default: the run's
        [analysis] section.

    Returns
    -------
    FrontFrames : a row per frame, x0(y) per frame, the rms growth rate; also written to
        front_frames.csv and front_frames.npz in run_dir.
    """
    if threshold is not None and not threshold > 0:
        raise ArgumentError("{threshold} must be > 0, got {v}", "threshold", v=threshold)
    if field not in (None, "A", "h"):
        raise ArgumentError("{field} must be 'A' or 'h', got {v!r}", "field", v=field)
    record = load_run(run_dir)
    cfg = record.config
    adapter = Adapter(base_domain(cfg.mesh, cfg.adapt), cfg.adapt) if cfg.adapt.enabled else None
    fa = None if adapter else front_analysis_of(from_settings(cfg.mesh), cfg.analysis, cfg.initial.h0, None,
                                                threshold, field)
    rows, x0s, nodes = [], [], -1
    for t, path in record.frames:
        m = read_frame(path)
        if adapter is not None and nodes != len(m.points):  # each frame on its own mesh
            dom = adapter.domain_of(m.points[:, :2].T, m.cells_dict["triangle"].T)
            previous = fa.previous if fa is not None else None
            fa = front_analysis_of(dom, cfg.analysis, cfg.initial.h0, adapter, threshold, field)
            fa.previous, nodes = previous, len(m.points)
        assert fa is not None  # a fixed mesh's, or the first frame's mesh's
        row, x0 = fa.observe(m.point_data["h"], m.point_data["A"], cfg.initial.h0)
        rows.append(dict(t=t, **row))
        x0s.append(x0)
    record_files(run_dir, ["front_frames.csv", "front_frames.npz"])  # the run's, for its --force
    write_csv(os.path.join(run_dir, "front_frames.csv"), rows, FRAME_COLUMNS)
    assert fa is not None  # a run lists at least one frame (read_series)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, t=np.array([r["t"] for r in rows]), y=fa.y, x0=np.array(x0s))
    atomic_write(os.path.join(run_dir, "front_frames.npz"), write)
    rate = linear_growth_rate([r["t"] for r in rows], [r["x0_rms"] for r in rows])
    return FrontFrames(rows, fa.y, np.array(x0s), rate)


def _nearest(entries, t):
    return min(entries, key=lambda e: abs(e[0] - t))


THIN = 0.1  # a domain narrower than this fraction of its length is drawn with y stretched


def frames(run_dir: str, times, out_dir: str | None = None, dark: bool = False, pdf: bool = False) -> list[str]:
    """h_t<T>.png (and .pdf) of h at the saved frames nearest to ``times``: grey, white = thick, one
    scale for the run, axes in grains, the true aspect (a thin strip drawn wide), the front x0(y)
    in red, a colour bar and a title that says which run and when. ``dark``: a dark background."""
    plt = _pyplot()
    out_dir = out_dir or run_dir
    entries = read_series(run_dir)
    lo, hi = _h_range(entries)
    front = load_front(run_dir) if os.path.exists(os.path.join(run_dir, FRONT)) else None
    written = []
    for t in times:
        tf, path = _nearest(entries, t)
        m = read_frame(path)
        p = m.points[:, :2]
        aspect = float(np.ptp(p[:, 1]) / max(np.ptp(p[:, 0]), 1e-12))
        width, thin = 10.0, aspect < THIN
        with plt.style.context("dark_background" if dark else "default"):
            fig, ax = plt.subplots(figsize=(width, 2.6 if thin else min(max(2.6, width * aspect + 1.2), 9.0)))
            art, _ = draw_h(ax, m, lo, hi, front, tf)
            ax.set_title(f"h at t = {tf:g}  ({os.path.basename(os.path.abspath(run_dir))})")
            fig.colorbar(art, ax=ax, label="h (grains)", pad=0.02)
            ylabel = "y (grains)"
            if thin:  # a strip 4 wide and 150 long would be a line: stretch y, and say so
                ax.set_aspect("auto")
                box = ax.get_position()
                shown = (box.height * fig.get_figheight()) / (box.width * fig.get_figwidth())
                ylabel = f"y (grains,\nstretched {shown / aspect:.0f}x)"
            ax.set_ylabel(ylabel)
            for ext in ("png", "pdf") if pdf else ("png",):
                name = os.path.join(out_dir, f"h_t{tf:g}.{ext}")
                record_files(out_dir, [os.path.basename(name)])
                atomic_write(name, lambda tmp, e=ext: fig.savefig(tmp, dpi=150, format=e, bbox_inches="tight"))
                written.append(name)
            plt.close(fig)
    return written


def _h_range(entries):
    first = read_frame(entries[0][1]).point_data["h"]
    last = read_frame(entries[-1][1]).point_data["h"]
    return float(min(first.min(), last.min())), float(max(first.max(), last.max()))


def animation(run_dir: str, path: str | None = None, size=(800, 600), fps: int = 8) -> str:
    """A GIF of h over all saved frames."""
    pv = require("pyvista")

    entries = read_series(run_dir)
    for _, f in entries:
        read_frame(f)  # every frame whole before the GIF is begun
    lo, hi = _h_range(entries)
    path = path or os.path.join(run_dir, "h.gif")
    record_files(os.path.dirname(path), [os.path.basename(path)])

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


def front_plots(run_dir: str, out_dir: str | None = None, curves: int = 6) -> tuple[str, float]:
    """front.png: x0(y) at a few times, rms(t) (log) with the fitted rate, dominant wavelength vs t.
    Returns its path and that rate."""
    fr = load_front(run_dir) if os.path.exists(os.path.join(run_dir, FRONT)) else None
    d = read_diagnostics(os.path.join(run_dir, DIAGNOSTICS))
    rate = linear_growth_rate(d["t"], d["x0_rms"])
    record_files(out_dir or run_dir, ["front.png"])
    return plots.front_history(fr, d, rate, os.path.join(out_dir or run_dir, "front.png"), curves), rate


@dataclass
class Rendering:
    """The pictures ``render`` wrote, and the rms growth rate front.png shows.

    Attributes
    ----------
    paths : list of str
        The files written.
    growth_rate : float
        The rms growth rate of x0 that front.png shows.
    """
    paths: list[str]
    growth_rate: float


@checked
def render(run_dir: str, times: Sequence[float] | np.ndarray | None = None, gif: bool = False, dark: bool = False,
           pdf: bool = False) -> Rendering:
    """Pictures of a run, written into its directory.

    Parameters
    ----------
    run_dir : a run directory.
    times : h is drawn at the saved frames nearest these times (default: first, middle, last):
        h_t<T>.png, grey, white = thick, as the paper's Fig. 3.
    gif : also h.gif, an animation of every frame.
    dark : the pictures on a dark background (default: light).
    pdf : each picture also as PDF.

    Returns
    -------
    Rendering : the files written (with front.png: x0(y), its rms, the dominant wavelength).
    """
    entries = read_series(run_dir)
    times = list(times) if times else [entries[0][0], entries[len(entries) // 2][0], entries[-1][0]]
    saved = [e[0] for e in entries]
    reach = max(np.diff(saved).max(initial=0.0), 1e-9)  # the nearest frame must be a neighbour
    for t in times:
        if not (np.isfinite(t) and saved[0] - reach <= t <= saved[-1] + reach):
            raise ArgumentError("{times}: {v:g} is not a time of this run (frames at t = {a:g} ... {b:g})", "times",
                                v=float(t), a=saved[0], b=saved[-1])
    written = frames(run_dir, times, dark=dark, pdf=pdf)
    path, rate = front_plots(run_dir)
    written.append(path)
    if gif:
        written.append(animation(run_dir))
    return Rendering(written, rate)
