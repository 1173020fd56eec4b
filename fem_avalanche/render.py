"""Pictures and offline analysis of a finished (or running) run directory.

* ``analyze(run_dir)``: the front analysis (``analysis.FrontAnalysis``) of every saved frame of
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

from . import config as config_mod
from .output import FRONT, PVD, atomic_text, atomic_write, load_front

FRAME_COLUMNS = ["t", "x0_mean", "x0_rms", "x0_q_dominant", "fingers", "m_mean", "m_rms"]


def series(run_dir: str) -> list[tuple[float, str]]:
    """(t, path) of every frame listed in fields.pvd."""
    path = os.path.join(run_dir, PVD)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no {PVD} in {run_dir}: not a run directory")
    root = ET.parse(path).getroot()
    return [(float(d.get("timestep")), os.path.join(run_dir, d.get("file"))) for d in root.iter("DataSet")]


def _run_config(run_dir: str):
    return config_mod.load(os.path.join(run_dir, "config.toml"))


def analyze(run_dir: str, threshold: float | None = None, field: str | None = None) -> dict:
    """Front analysis of each saved frame; writes front_frames.csv and front_frames.npz."""
    import meshio

    from .analysis import FrontAnalysis
    from .mesh import from_settings

    cfg = _run_config(run_dir)
    a = cfg.analysis
    h0 = cfg.initial.h0
    fa = FrontAnalysis(from_settings(cfg.mesh), threshold or a.front_threshold, field or a.front_field, h0,
                       a.lines or None)
    rows, x0s = [], []
    for t, path in series(run_dir):
        m = meshio.read(path)
        row, x0 = fa.measure(m.point_data["h"], m.point_data["A"], h0)
        rows.append(dict(t=t, **row))
        x0s.append(x0)
    text = ",".join(FRAME_COLUMNS) + "\n" + "\n".join(",".join(repr(float(r[c])) for c in FRAME_COLUMNS)
                                                      for r in rows) + "\n"
    atomic_text(os.path.join(run_dir, "front_frames.csv"), text)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, t=np.array([r["t"] for r in rows]), y=fa.y, x0=np.array(x0s))
    atomic_write(os.path.join(run_dir, "front_frames.npz"), write)
    return dict(rows=rows, y=fa.y, x0=np.array(x0s))


def growth_rate(t, rms, t_from=None, t_to=None) -> float:
    """Least-squares slope of log rms over [t_from, t_to] (default: the second half)."""
    t, rms = np.asarray(t), np.asarray(rms)
    t_from = t[0] + 0.5 * (t[-1] - t[0]) if t_from is None else t_from
    t_to = t[-1] if t_to is None else t_to
    ok = (t >= t_from) & (t <= t_to) & np.isfinite(rms) & (rms > 0)
    if ok.sum() < 3:
        return float("nan")
    return float(np.polyfit(t[ok], np.log(rms[ok]), 1)[0])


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
    import meshio
    first = meshio.read(entries[0][1]).point_data["h"]
    last = meshio.read(entries[-1][1]).point_data["h"]
    return float(min(first.min(), last.min())), float(max(first.max(), last.max()))


def animation(run_dir: str, path: str | None = None, size=(800, 600), fps: int = 8) -> str:
    """A GIF of h over all saved frames."""
    import pyvista as pv

    entries = series(run_dir)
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
    """x0(y) at a few times, rms(t) (log) with the fitted rate, dominant wavelength vs t."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .output import read_diagnostics

    out_dir = out_dir or run_dir
    fr = load_front(run_dir) if os.path.exists(os.path.join(run_dir, FRONT)) else None
    d = read_diagnostics(os.path.join(run_dir, "diagnostics.csv"))
    rate = growth_rate(d["t"], d["x0_rms"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    if fr is not None and len(fr["t"]):
        for k in np.unique(np.linspace(0, len(fr["t"]) - 1, curves).round().astype(int)):
            if not np.isfinite(fr["x0"][k]).any():
                continue  # no front (the avalanche stopped, or left the domain)
            axes[0].plot(fr["y"], fr["x0"][k] - np.nanmean(fr["x0"][k]), label=f"t = {fr['t'][k]:.4g}")
        axes[0].legend(fontsize=7)
    axes[0].set_xlabel("y")
    axes[0].set_ylabel("x0(y) - mean")
    axes[1].semilogy(d["t"], d["x0_rms"], "-")
    if np.isfinite(rate):
        t2 = d["t"][d["t"] >= d["t"][0] + 0.5 * (d["t"][-1] - d["t"][0])]
        ok = np.isfinite(d["x0_rms"]) & (d["x0_rms"] > 0) & (d["t"] >= t2[0])
        c = np.polyfit(d["t"][ok], np.log(d["x0_rms"][ok]), 1)
        axes[1].semilogy(t2, np.exp(np.polyval(c, t2)), "--", label=f"rate {rate:.3g}")
        axes[1].legend(fontsize=8)
    axes[1].set_xlabel("t")
    axes[1].set_ylabel("rms of x0")
    with np.errstate(divide="ignore"):
        axes[2].plot(d["t"], 2 * np.pi / d["x0_q_dominant"], "-")
    axes[2].set_xlabel("t")
    axes[2].set_ylabel("dominant wavelength 2 pi / q")
    fig.tight_layout()
    path = os.path.join(out_dir, "front.png")
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)
    return dict(path=path, growth_rate=rate)
