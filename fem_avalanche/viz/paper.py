"""The paper's figures in its layout, with matplotlib: ``fig1`` (V(m) and soliton profiles),
``fig2`` (lambda(q) for several alpha, and q*(alpha)), ``fig3`` (h at three times of a run).

Each computes what it draws through the library's own calls (``onedim.line_tools``; a run directory
for fig3) and writes one file, PNG, PDF or SVG by its extension. ``quick``: coarse lines and
fewer points, under a minute (the test's mode); the default is the converged version.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..arguments import checked
from ..config import loader as config_mod
from ..config.loader import Config
from ..config.settings import Parameters
from ..errors import ArgumentError
from ..files import CHECKPOINT, CONFIG, PVD, atomic_write
from ..onedim import line_tools
from ..progress import duration, report
from ..runner.output import load_front, read_frame, read_series
from ..runner.simulation import Simulation
from .plots import _pyplot

FORMATS = ("png", "pdf", "svg")
# The paper's Fig. 1 (its beta = 2 is our beta = -2, docs/paper.md): (delta0, alpha, its (m, V) points)
FIG1_CASES = ((1.0, 0.08, ((147.7, 2.72), (211.0, 3.12))), (1.15, 0.025, ((62.0, 0.86),)))
FIG2_ALPHAS = (0.04, 0.08, 0.12)
FIG2_PAPER_ALPHA = 0.08  # its Fig. 2 curve; the others show the trend
MAX_PANELS = 12  # fig3's panels: the paper has 3
FIG3_TIMES = (170.0, 300.0, 500.0)
QUICK_TIMES = (60.0, 120.0, 180.0)  # the reduced case's panels (fig3_quick)
SECONDS = {"fig1": (15, 35), "fig2": (25, 60), "fig3": (90, 10)}  # (quick, default), here; fig3 quick: its run


@dataclass
class Figure:
    """A figure written: its file and the numbers it shows (per panel or curve).

    Attributes
    ----------
    path : str
        The file written.
    numbers : dict
        The numbers it shows, by panel or curve.
    """
    path: str
    numbers: dict


def _format(out: str) -> str:
    ext = os.path.splitext(out)[1].lower().lstrip(".")
    if ext not in FORMATS:
        raise ArgumentError("{out} must end in .png, .pdf or .svg, got {v!r}", "out", v=out)
    return ext


def _save(fig, out: str, ext: str) -> str:
    atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=200, format=ext, bbox_inches="tight"))
    _pyplot().close(fig)
    return out


def fig3(run_dir: str, out: str, times=FIG3_TIMES, note: str = "") -> Figure:
    """h at the saved frames nearest ``times`` (the paper: t = 170, 300, 500), three panels side
    by side, grey (white = thick) on one scale, with the leading edge x0(y) in red; ``note``
    printed above them."""
    ext = _format(out)
    entries, saved = _frames_at(run_dir, times)
    picked = [entries[int(np.argmin(np.abs(saved - t)))] for t in times]
    meshes = [read_frame(path) for _, path in picked]
    lo = min(float(m.point_data["h"].min()) for m in meshes)
    hi = max(float(m.point_data["h"].max()) for m in meshes)
    front = load_front(run_dir) if os.path.exists(os.path.join(run_dir, "front.npz")) else None
    plt = _pyplot()
    p = meshes[0].points
    aspect = float(np.ptp(p[:, 1]) / max(np.ptp(p[:, 0]), 1e-300))
    n = len(picked)
    # a strip: panels stacked, each as wide as the page and at least STRIP_HEIGHT high (y then
    # stretched, and said so), so that its labels keep apart
    stretch = max(1.0, STRIP_HEIGHT / (STRIP_WIDTH * aspect))
    if aspect < THIN:
        fig, axes = plt.subplots(n, 1, figsize=(STRIP_WIDTH, n * (STRIP_WIDTH * aspect * stretch + 0.9) + 0.8),
                                 sharex=True, squeeze=False)
        axes = axes[:, 0]
    else:
        fig, row = plt.subplots(1, n, figsize=(4.2 * n, 3.6), sharey=True, squeeze=False)
        axes = row[0]
    numbers: dict[str, Any] = {}
    for ax, (t, _), m in zip(axes, picked, meshes):
        art, x0 = draw_h(ax, m, lo, hi, front, t)
        if x0 is not None:
            numbers[f"t={t:g}"] = dict(x0_mean=float(np.nanmean(x0)), x0_rms=float(np.nanstd(x0)))
        stretched = aspect < THIN and stretch > 1.05
        ax.set_title(f"t = {t:g}" + (f" (y stretched {stretch:.3g}x)" if stretched else ""), fontsize=9)
        if aspect < THIN:
            ax.set_aspect(stretch)
            ax.set_yticks([float(m.points[:, 1].min()), float(m.points[:, 1].max())])
            if ax is not axes[-1]:
                ax.set_xlabel("")
        else:
            ax.yaxis.set_major_locator(plt.MaxNLocator(nbins=4))
    for ax in (axes if aspect < THIN else axes[:1]):
        ax.set_ylabel("y (grains)" if aspect >= THIN or STRIP_WIDTH * aspect * stretch > 1.2 else "y")
    fig.colorbar(art, ax=list(axes), shrink=0.8, label="h (grains)",
                 orientation="horizontal" if aspect < THIN else "vertical", aspect=40 if aspect < THIN else 20)
    if note:
        fig.suptitle(note, fontsize=10, color="#d62728")
    return Figure(_save(fig, out, ext), numbers)


THIN = 0.3  # a domain's y extent below this fraction of its x extent is drawn as a strip
STRIP_WIDTH, STRIP_HEIGHT = 8.0, 0.6  # inches: a strip's panel, and its least height


def quick_fig3_config(t_end: float = QUICK_TIMES[-1]) -> Config:
    """The reduced Fig. 3 of ``figure fig3 --quick``: the paper's parameters and stripe
    (examples/fig3.toml) on a 300 x 225 patch (a quarter) of its 600 x 450 domain, dx = 2 (the converged runs
    take 0.25-0.5), with noise 0.2 on a 16-grain lattice (the paper's: small) so that fingers show
    by t = 180, not 300-500, and the lumped scheme. A picture of the mechanism, not of the
    paper's numbers."""
    return Config().updated(
        mesh=dict(kind="rectangle", Lx=300.0, Ly=225.0, dx=2.0),
        parameters=dict(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0),
        initial=dict(h0=2.285, dh=2.0, width=20.0, x_center=50.0, A0=1.0, noise=0.2, noise_length=16.0, seed=1),
        time=dict(t_end=t_end, rtol=1e-2, atol=1e-2, dt_max=2.0), output=dict(interval=10.0),
        # the lumped scheme: on cells above 0.5 the default's consistent h-mass grows a transverse
        # mode of its own (docs/accuracy.md), which a picture of fingering must not show
        scheme=dict(mass_h="lumped", mass_A="lumped", reaction="nodal", mobility="centroid"))


def fig3_quick(out: str, run_dir: str, cfg: Config | None = None) -> Figure:
    """``fig3`` of the reduced case (``quick_fig3_config``) at t = 60, 120, 180, its run made in
    ``run_dir`` first (a finished one of the same config is drawn again, a stopped one continued)."""
    cfg = cfg or quick_fig3_config()
    done = False
    if os.path.isfile(os.path.join(run_dir, CONFIG)):
        same = config_mod.load_saved(os.path.join(run_dir, CONFIG)).to_dict() == cfg.to_dict()
        if not same:
            raise ArgumentError("{run} {v} holds another run; give the reduced case a new directory", "run", v=run_dir)
        done = os.path.isfile(os.path.join(run_dir, PVD)) and read_series(run_dir)[-1][0] >= cfg.time.t_end - 1e-9
    if not done:
        restart = os.path.isfile(os.path.join(run_dir, CHECKPOINT))
        Simulation(cfg).run(run_dir, restart=restart)
    times = [t for t in QUICK_TIMES if t <= cfg.time.t_end] or [cfg.time.t_end]
    fig = fig3(run_dir, out, times, note=QUICK_NOTE)
    fig.numbers["reduced case"] = f"{run_dir} (not the paper's Fig. 3: {QUICK_NOTE})"
    return fig


QUICK_NOTE = "the reduced case: a 300 x 225 patch, dx = 2, noise 0.2"


NOT_DOMAIN = "#9eb3c8"  # a grey-blue the grey map never takes: outside a chute, in an obstacle


def draw_h(ax, m, lo: float, hi: float, front: dict | None = None, t: float | None = None):
    """h of the frame ``m`` (meshio) on ``ax``: grey, white = thick, on [lo, hi], the true aspect,
    axes in grains, what is not domain in ``NOT_DOMAIN``, and the leading edge x0(y) of ``front``
    at t in red (its periodic image on the domain). Returns the colour artist and that x0 (None
    without a front)."""
    ax.set_facecolor(NOT_DOMAIN)  # white there would read as the thickest layer
    p, tri = m.points[:, :2], m.cells_dict["triangle"]
    art = ax.tripcolor(p[:, 0], p[:, 1], tri, m.point_data["h"], cmap="gray", vmin=lo, vmax=hi,
                       shading="gouraud", rasterized=True)
    x_lo, x_hi = float(p[:, 0].min()), float(p[:, 0].max())
    x0 = None
    if front is not None and t is not None and len(front["t"]):
        k = int(np.argmin(np.abs(front["t"] - t)))
        x0 = front["x0"][k]
        ax.plot(x_lo + np.mod(x0 - x_lo, x_hi - x_lo), front["y"], ".", color="#d62728", ms=1.5)
    ax.set_xlabel("x (grains, downhill)")
    ax.set_aspect("equal")
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(float(p[:, 1].min()), float(p[:, 1].max()))
    return art, x0


def _frames_at(run_dir: str, times):
    """The run's frames and their times, once every one of ``times`` is checked to lie among them."""
    entries = read_series(run_dir)
    saved = np.array([e[0] for e in entries])
    for t in times:
        if not (np.isfinite(t) and saved[0] <= t <= saved[-1] + 1e-9):
            raise ArgumentError("{times}: {v:g} is not a time of this run (frames at t = {a:g} ... {b:g})", "times",
                                v=float(t), a=saved[0], b=saved[-1])
    return entries, saved


def fig1(out: str, quick: bool = False, phi: float = 0.5, beta: float = -2.0) -> Figure:
    """V(m) for the paper's two parameter sets with its three (m, V) points marked, and the
    profiles h(x), A(x) of the solitons of those masses (top: V(m); bottom: profiles)."""
    ext = _format(out)
    dx = 0.5 if quick else 0.25
    n = 8 if quick else 25
    plt = _pyplot()
    fig, (ax_v, ax_p) = plt.subplots(2, 1, figsize=(6.4, 7.2))
    numbers: dict[str, Any] = {}
    for (delta0, alpha, points), color in zip(FIG1_CASES, ("#1f77b4", "#ff7f0e")):
        params = Parameters(alpha=alpha, phi=phi, delta0=delta0, beta=beta)
        marked = [m for m, _ in points]
        masses = np.unique(np.r_[np.linspace(30.0, 1.15 * max(marked), n), marked])
        fam = line_tools.soliton_family(params, ms=masses, dx=dx).solitons  # what soliton-family --m-range gives
        label = f"delta0 = {delta0:g}, alpha = {alpha:g}"
        ax_v.plot([s.m for s in fam], [s.V for s in fam], "-", color=color, label=label)
        for (m_p, V_p), (h_style, a_style) in zip(points, (("-", ":"), ("--", "-."))):
            ax_v.plot([m_p], [V_p], "s", color=color, mfc="none", ms=7)
            hit = [s for s in fam if abs(s.m - m_p) < 1e-6 * m_p]
            if hit:
                s = hit[0]
                numbers[f"{label}, m = {m_p:g}"] = dict(V=s.V, V_paper=V_p)
                ax_p.plot(s.x, s.h, h_style, color=color, label=f"h, m = {m_p:g} (V = {s.V:.2f}; paper {V_p:g})")
                ax_p.plot(s.x, s.h0 + s.A, a_style, color=color, lw=1, label=f"h0 + A, m = {m_p:g}")
    ax_v.set_xlabel("trapped mass m (grains$^2$)")
    ax_v.set_ylabel("soliton speed V (grains / time)")
    ax_v.legend(fontsize=8, title="squares: the paper's Fig. 1", title_fontsize=8)
    ax_p.set_xlabel("x - x_front (grains)")
    ax_p.set_ylabel("h, h0 + A (grains)")
    ax_p.set_xlim(-250, 20)
    ax_p.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"phi = {phi:g}, beta = {beta:g}; line dx = {dx:g}", fontsize=9)
    fig.tight_layout()
    return Figure(_save(fig, out, ext), numbers)


def fig2(out: str, quick: bool = False, delta0: float = 1.15, m: float = 102.0, alphas=FIG2_ALPHAS) -> Figure:
    """lambda(q) at fixed trapped mass m for several alpha (solid: the linearized equations;
    dashed: the reduced theory, Eq. (l0)), and beside it (the paper's inset) q*(alpha) down to
    alpha_c, marked."""
    ext = _format(out)
    dx = 0.5 if quick else 0.25
    qs = np.linspace(0.0, 0.2, 11 if quick else 41)
    base = Parameters(delta0=delta0)
    plt = _pyplot()
    # side by side, not inset: an inset hid the dashed lines and a zero crossing
    fig, (ax, ax_q) = plt.subplots(1, 2, figsize=(9.6, 4.2), gridspec_kw=dict(width_ratios=(1.6, 1.0)))
    numbers: dict[str, Any] = {}
    for alpha in alphas:
        rep = line_tools.stability(replace(base, alpha=float(alpha)), m=m, qs=qs, dx=dx, x_min=-200.0)
        res = rep.result
        papers = " (the paper's Fig. 2)" if np.isclose(alpha, FIG2_PAPER_ALPHA) else ""
        line, = ax.plot(res.qs, res.lam.real, "-", label=f"alpha = {alpha:g}{papers}")
        ax.plot(res.qs, res.reduced.growth_rate(res.qs), "--", color=line.get_color())
        numbers[f"alpha={alpha:g}"] = dict(q_star=res.q_star, lambda_star=res.lambda_star)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("transverse wavenumber q (1 / grains)")
    ax.set_ylabel("growth rate lambda (1 / time)")
    ax.legend(fontsize=8, title=f"m = {m:g}, delta0 = {delta0:g}; dashed: Eq. (l0)", title_fontsize=8,
              loc="lower left")
    scan = line_tools.stability_scan(base, alphas=np.linspace(0.01, 0.14, 4 if quick else 14), m=m,
                                qs=np.linspace(0.0, 0.2, 9 if quick else 41), dx=dx, x_min=-200.0)
    rows = sorted(scan.rows, key=lambda r: r["alpha"])
    ax_q.plot([r["alpha"] for r in rows], [r["q_star"] for r in rows], "o-", ms=3, color="0.2")
    if scan.alpha_c is not None:
        ax_q.axvline(scan.alpha_c, ls=":", color="#d62728", label=f"alpha_c = {scan.alpha_c:.3g} (q* -> 0)")
        ax_q.legend(fontsize=8, loc="lower right")
    ax_q.set_xlabel("alpha")
    ax_q.set_ylabel("most unstable q* (1 / grains)")
    ax_q.set_title("the paper's inset: q*(alpha)", fontsize=9)
    numbers["alpha_c"] = "not in the scanned range" if scan.alpha_c is None else scan.alpha_c
    fig.tight_layout()
    return Figure(_save(fig, out, ext), numbers)


def expected_seconds(name: str, quick: bool) -> int:
    return SECONDS[name][0 if quick else 1]


@checked
def figure(name: str, out: str, run: str | None = None, times: Sequence[float] | np.ndarray | None = None,
           quick: bool = False, overwrite: bool = False) -> Figure:
    """The paper's figure ``name`` ("fig1", "fig2", "fig3") written to ``out`` (.png, .pdf, .svg).

    Parameters
    ----------
    name : which figure.
    out : the file; an existing one is replaced only with ``overwrite``.
    run : fig3: the run directory whose frames it draws (a run of examples/fig3_adaptive.toml);
        with ``quick``: where the reduced case is run (default: ``out`` without its extension,
        plus ``_run``).
    times : fig3: the times of its panels (default 170, 300, 500).
    quick : fig1, fig2: coarse lines and fewer points (under a minute); default: converged.
        fig3: a reduced case run here (``quick_fig3_config``), drawn at t = 60, 120, 180.
    overwrite : replace an existing ``out``.

    Returns
    -------
    Figure : the file and the numbers it shows.
    """
    if name not in SECONDS:
        raise ArgumentError("{name} must be fig1, fig2 or fig3, got {v!r}", "name", v=name)
    _format(out)
    if name == "fig3" and not run and not quick:
        raise ArgumentError("{run}: fig3 draws a run's frames: give its directory, or {quick} for a reduced case"
                            " run here", "run", "quick")
    for given, arg in ((run is not None, "run"), (times is not None, "times")):
        if given and name != "fig3":  # a flag that would change nothing is refused, not ignored
            raise ArgumentError("{" + arg + "} applies to fig3 (a run's frames), not {name}", arg, name=name)
    if quick and name == "fig3" and times is not None:
        raise ArgumentError("{times}: the reduced case's panels are t = 60, 120, 180", "times")
    if times is not None and not 1 <= len(times) <= MAX_PANELS:
        raise ArgumentError("{times}: from 1 to {k} panels, got {n}", "times", k=MAX_PANELS, n=len(times))
    if os.path.isdir(out):
        raise ArgumentError("{out} {v} is a directory, not a file", "out", v=out)
    if os.path.exists(out) and not overwrite:
        raise ArgumentError("{out} {v} exists; {overwrite} replaces it", "out", "overwrite", v=out)
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        raise ArgumentError("{out}: its directory {v} does not exist", "out", v=parent)
    times = FIG3_TIMES if times is None else times
    if name == "fig3" and quick:
        run = run or os.path.splitext(out)[0] + "_run"
        report("figure", f"fig3 --quick: {QUICK_NOTE} (not the paper's Fig. 3), run into {run}; about"
                         f" {duration(expected_seconds(name, quick))} here")
        return fig3_quick(out, run)
    if name == "fig3":
        assert run is not None  # checked above
        _frames_at(run, times)
    report("figure", f"{name}: about {expected_seconds(name, quick)} s here" + (" (quick: coarse)" if quick else ""))
    if run is not None and name == "fig3":
        return fig3(run, out, times)
    return (fig1 if name == "fig1" else fig2)(out, quick=quick)
