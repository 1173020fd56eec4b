"""Every matplotlib figure of the package (off-screen, saved atomically as PNG).

The numerics return data (solitons, spectra, studies, run files); these functions only draw it.
"""
from __future__ import annotations

import numpy as np

from ..files import atomic_write
from ..runner.analysis import LINEAR_RMS


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: str, dpi: int = 120) -> str:
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    _pyplot().close(fig)
    return path


def _title(p, **extra) -> str:
    items = [f"alpha = {p.alpha:g}", f"delta0 = {p.delta0:g}", f"beta = {p.beta:g}", f"phi = {p.phi:g}"]
    return ", ".join(items + [f"{k} = {v:.4g}" for k, v in extra.items()])


def family(fam, path: str, members: int = 3) -> str:
    """Profiles h(x) and A(x) of a few solitons and, inset, V against m (like the paper's Fig. 1)."""
    fig, (ax_h, ax_A) = _pyplot().subplots(2, 1, figsize=(6, 6), sharex=True)
    pick = np.unique(np.linspace(0, len(fam) - 1, min(members, len(fam))).round().astype(int))
    for i, style in zip(pick, ("-", "--", "-.", ":")):
        s = fam[i]
        label = f"m = {s.m:.1f}, V = {s.V:.2f}"
        ax_h.plot(s.x, s.h, style, label=label)
        ax_A.plot(s.x, s.A, style, label=label)
    ax_h.set_ylabel("h")
    ax_A.set_ylabel("A")
    ax_A.set_xlabel("x - x_front")
    ax_h.legend(loc="lower left", fontsize=8)
    inset = ax_h.inset_axes([0.1, 0.42, 0.3, 0.5])
    inset.plot([s.m for s in fam], [s.V for s in fam], "o-", ms=3)
    inset.set_xlabel("m", fontsize=8)
    inset.set_ylabel("V", fontsize=8)
    inset.tick_params(labelsize=7)
    fig.suptitle(_title(fam[0].params), fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def dispersion(res, path: str) -> str:
    """lambda(q): numerical (solid) and the reduced Eq. (l0) (dashed), like the paper's Fig. 2."""
    fig, ax = _pyplot().subplots(figsize=(6, 4))
    ax.plot(res.qs, res.lam.real, "-", label="numerical (linearized 2D equations)")
    ax.plot(res.qs, res.reduced.growth_rate(res.qs), "--", label="reduced theory, Eq. (l0)")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.plot([res.q_star], [res.lambda_star], "o", ms=4, label=f"q* = {res.q_star:.4g}, lambda* = {res.lambda_star:.3g}")
    lo = min(res.lam.real.min(), 0.0)
    ax.set_ylim(max(lo, -3 * max(abs(res.lambda_star), 1e-3)), 1.6 * max(res.lambda_star, 1e-3))
    ax.set_xlabel("q")
    ax.set_ylabel("lambda")
    ax.set_title(_title(res.sol.params, m=res.sol.m), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def alpha_scan(scan, path: str) -> str:
    """q* against alpha (the paper's Fig. 2 inset)."""
    fig, ax = _pyplot().subplots(figsize=(5, 3.5))
    a = [r["alpha"] for r in scan.rows]
    ax.plot(a, [r["q_star"] for r in scan.rows], "o-", ms=3)
    if scan.alpha_c is not None:
        ax.axvline(scan.alpha_c, ls=":", color="0.4", label=f"alpha_c = {scan.alpha_c:.4g}")
        ax.legend(fontsize=8)
    ax.set_xlabel("alpha")
    ax.set_ylabel("q*")
    ax.set_title(f"delta0 = {scan.delta0:g}, beta = {scan.beta:g}, phi = {scan.phi:g}, m = {scan.m:g}",
                 fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def convergence(study, path: str) -> str:
    """Log-log plot of a study's errors with reference slopes, or of its successive differences
    relative to the values."""
    fig, ax = _pyplot().subplots(figsize=(5.5, 4.2))
    if study.expected:
        s = np.array([r[study.x] for r in study.rows])
        for c in study.expected:
            e = np.array([r[c] for r in study.rows])
            ax.loglog(s, e, "o-", label=f"{c} (order {study.rows[-1]['p_' + c]:.2f})")
        for p in sorted(set(study.expected.values())):
            e0 = 0.5 * min(r[c] for r in study.rows for c in study.expected if study.expected[c] == p)
            ax.loglog(s, e0 * (s / s[-1]) ** p, "k:", lw=0.8)
            ax.annotate(f"slope {p}", (s[0], e0 * (s[0] / s[-1]) ** p), fontsize=8)
        ax.set_xlabel("dt" if study.x == "dt" else "mesh size h = L / n")
        ax.set_ylabel("error")
    else:
        for q in dict.fromkeys(r["quantity"] for r in study.rows):
            rr = [r for r in study.rows if r["quantity"] == q and np.isfinite(r["diff"])]
            # relative, so that quantities of any magnitude share the axis
            ax.loglog([r["size"] for r in rr], [abs(r["diff"] / r["value"]) for r in rr], "o-", label=q)
        finite = [r for r in study.rows if np.isfinite(r["diff"]) and r["diff"] != 0]
        if finite:  # guides through the smallest difference: what orders 1 and 2 would give
            s = np.array(sorted({r["size"] for r in finite}))
            e0 = min(abs(r["diff"] / r["value"]) for r in finite)
            for p, style in ((1, "k:"), (2, "k--")):
                ax.loglog(s, e0 * (s / s[0]) ** p, style, lw=0.8, label=f"order {p}")
        ax.set_xlabel(study.size_label)
        ax.set_ylabel("|successive difference| / |value|")
    sizes = sorted({float(r[study.x if study.expected else "size"]) for r in study.rows})
    # a label at each size studied (a factor 2 apart), none at the minor decades: they overprinted
    ax.set_xticks(sizes, [f"{v:.3g}" for v in sizes], fontsize=8)
    ax.xaxis.set_minor_formatter(_pyplot().NullFormatter())
    ax.set_title(study.name.split("(")[0], fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def front_history(front: dict | None, diag: dict, rate: float, path: str, curves: int = 6) -> str:
    """x0(y) at a few times, rms of x0 (log) with the fitted rate ``rate`` (its linear stage),
    and the dominant wavelength against t (coarsening). ``front``: front.npz; ``diag``: diagnostics."""
    fig, axes = _pyplot().subplots(1, 3, figsize=(14, 4))
    if front is not None and len(front["t"]):
        for k in np.unique(np.linspace(0, len(front["t"]) - 1, curves).round().astype(int)):
            if not np.isfinite(front["x0"][k]).any():
                continue  # no front (the avalanche stopped, or left the domain)
            axes[0].plot(front["y"], front["x0"][k] - np.nanmean(front["x0"][k]), label=f"t = {front['t'][k]:.4g}")
        axes[0].legend(fontsize=7)
    axes[0].set_xlabel("y")
    axes[0].set_ylabel("x0(y) - mean")
    t, rms = diag["t"], diag["x0_rms"]
    axes[1].semilogy(t, rms, "-")
    lo, hi = LINEAR_RMS
    linear = np.isfinite(rms) & (rms >= lo) & (rms <= hi)
    if np.isfinite(rate) and linear.sum() >= 2:
        c = np.polyfit(t[linear], np.log(rms[linear]), 1)
        axes[1].semilogy(t[linear], np.exp(np.polyval(c, t[linear])), "--",
                         label=f"rate {rate:.3g} (rms in [{lo:g}, {hi:g}])")
        axes[1].legend(fontsize=8)
    else:
        axes[1].set_title(f"no transverse modulation grew through [{lo:g}, {hi:g}]", fontsize=8)
    axes[1].set_xlabel("t")
    axes[1].set_ylabel("rms of x0")
    with np.errstate(divide="ignore"):
        axes[2].plot(t, 2 * np.pi / diag["x0_q_dominant"], "-")
    axes[2].set_xlabel("t")
    axes[2].set_ylabel("dominant wavelength 2 pi / q")
    fig.tight_layout()
    return _save(fig, path, dpi=110)


def member_labels(rows: list[dict], varied: list[str]) -> list[str]:
    """Each member by the values in which it differs from the first ("base" for the first)."""
    first = rows[0]
    def shown(v):
        return f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)
    return [", ".join(f"{k.split('.')[-1]} {shown(r[k])}" for k in varied if r[k] != first[k]) or "base" for r in rows]


def _value(r: dict, q: str) -> float:
    return float(r[q]) if r[q] not in ("", None) else np.nan


def with_data(rows: list[dict], quantities: list[str]) -> list[str]:
    """The quantities that some member that ended well has a finite value of: the panels drawn."""
    ok = [r for r in rows if r["status"] == "ok"]
    return [q for q in quantities if any(np.isfinite(_value(r, q)) for r in ok)]


def sweep_summary(rows: list[dict], varied: list[str], quantities: list[str], path: str) -> str:
    """Each extracted quantity (one panel each; failed members left out) against the first varied
    value, coloured by the second if the members form a grid of the two; otherwise (a zip of
    several keys, more than two, or a varied value that is not a number) against the members,
    each labelled by how it differs from the first."""
    plt = _pyplot()
    ok = [r for r in rows if r["status"] == "ok"]
    value = _value
    drawn = with_data(rows, quantities)
    empty = [q for q in quantities if q not in drawn]
    quantities = drawn
    n = max(1, len(quantities))
    cols = min(4, n)
    # a grid of numbers: a varied string (a mesh file, an expression, a scheme) is drawn by member
    numeric = all(isinstance(r[k], (int, float)) and not isinstance(r[k], bool) for r in rows for k in varied[:2])
    grid = numeric and (len(varied) == 1 or (len(varied) == 2 and len(rows) == len({r[varied[0]] for r in rows})
                                             * len({r[varied[1]] for r in rows})))
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(3.6 * cols, (2.9 if grid else 3.4)
                                                                     * ((n + cols - 1) // cols)), squeeze=False)
    x = varied[0]
    labels = member_labels(ok, varied) if ok and not grid else []
    for ax, q in zip(axes.flat, quantities):
        if not grid:
            ax.plot(range(len(ok)), [value(r, q) for r in ok], "o", ms=4)
            ax.set_xticks(range(len(ok)), labels, rotation=60, ha="right", fontsize=6)
        else:
            groups = sorted({r[varied[1]] for r in ok}) if len(varied) > 1 else [None]
            for g in groups:
                sel = [r for r in ok if g is None or r[varied[1]] == g]
                ax.plot([float(r[x]) for r in sel], [value(r, q) for r in sel], "o-" if len(groups) > 1 else "o",
                        ms=4, label=None if g is None else f"{varied[1]} = {g:g}")
            ax.set_xlabel(x, fontsize=8)
        ax.set_ylabel(q, fontsize=8)
        ax.tick_params(labelsize=7)
    if grid and len(varied) > 1 and ok:
        axes.flat[0].legend(fontsize=6)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{len(ok)} of {len(rows)} members" + (f"; no data for {', '.join(empty)}" if empty else ""),
                 fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def stability_map(grid: list[dict], threshold: list[dict], path: str) -> str:
    """q* over (alpha, delta0) as a map, with the threshold alpha_c(delta0) (q* -> 0) as a line:
    ``grid`` rows hold alpha, delta0, q_star; ``threshold`` rows delta0, alpha_c, alpha_c_reduced.
    The map is drawn down to the threshold, where q* = 0 by definition; alpha on a log axis."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 3.9))

    def number(r, k):
        return float(r[k]) if r.get(k) not in ("", None) else np.nan
    th = sorted((r for r in threshold if np.isfinite(number(r, "alpha_c"))), key=lambda r: float(r["delta0"]))
    a = np.array([number(r, "alpha") for r in grid] + [number(r, "alpha_c") for r in th])
    d = np.array([number(r, "delta0") for r in grid] + [number(r, "delta0") for r in th])
    q = np.array([number(r, "q_star") for r in grid] + [0.0] * len(th))
    ok = np.isfinite(q) & np.isfinite(a) & np.isfinite(d)
    if ok.sum() >= 3:
        tri = ax.tricontourf(np.log10(a[ok]), d[ok], q[ok], levels=12, cmap="viridis")
        fig.colorbar(tri, ax=ax, label="q*")
    n = len(grid)
    ax.plot(np.log10(a[:n][ok[:n]]), d[:n][ok[:n]], "k.", ms=3)
    if th:
        ax.plot(np.log10([float(r["alpha_c"]) for r in th]), [float(r["delta0"]) for r in th], "r-o", ms=3, lw=1.5,
                label="alpha_c (q* -> 0)")
        red = [r for r in th if np.isfinite(number(r, "alpha_c_reduced"))]
        ax.plot(np.log10([float(r["alpha_c_reduced"]) for r in red]), [float(r["delta0"]) for r in red], "r--",
                lw=1, label="alpha_c, reduced theory")
        ax.legend(fontsize=7, loc="upper right")
    ticks = [t for t in (0.01, 0.02, 0.05, 0.1, 0.2) if np.nanmin(a) / 1.5 <= t <= np.nanmax(a) * 1.5]
    ax.set_xticks(np.log10(ticks), [f"{t:g}" for t in ticks])
    ax.set_xlabel("alpha")
    ax.set_ylabel("delta0")
    ax.set_title("most unstable transverse wavenumber q*", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)
