"""Front diagnostics computed during a run.

x0(y): in each strip of y (width about two mesh sizes) the centroid of the fluidized material,
    x0 = int x A+ dx / int A+ dx,
taken on the circle (argument of int A+ exp(2 pi i x / Lx)) when x is periodic, and unwrapped in
time so that x0 keeps increasing as the avalanche passes through the periodic domain again and
again. centroid_x_mean / centroid_x_rms are the mean over y and the rms deviation from it: a
straight front has rms 0, a bulging one a growing rms. ``FrontAnalysis`` locates the leading edge
(a threshold contour, x0_* in diagnostics.csv) instead.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit
from scipy.integrate import trapezoid
from scipy.signal import find_peaks

from ..meshing.domain import Domain
from ..solver.owned import WHOLE
from .sampling import row_sampling_matrix, sampling_matrix


def fit_slope(t, y, log: bool = False, t_from: float | None = None, t_to: float | None = None,
              min_points: int = 2) -> float:
    """Least-squares slope of y (of log y if ``log``) against t over [t_from, t_to] (default: the
    second half of t); nan if fewer than ``min_points`` finite samples.

    Parameters
    ----------
    t, y : array_like
    log : bool
        Fit log y.
    t_from, t_to : float, optional
        The window.
    min_points : int

    Returns
    -------
    float
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    if len(t) == 0:
        return float("nan")
    t_from = t[0] + 0.5 * (t[-1] - t[0]) if t_from is None else t_from
    t_to = t[-1] if t_to is None else t_to
    ok = (t >= t_from) & (t <= t_to) & np.isfinite(y)
    if log:
        ok &= y > 0
    if ok.sum() < min_points:
        return float("nan")
    return float(np.polyfit(t[ok], np.log(y[ok]) if log else y[ok], 1)[0])


LINEAR_RMS = (0.05, 2.0)  # grains: the rms of x0 where a transverse mode grows linearly (above the noise)


def linear_growth_rate(t, rms) -> float:
    """The exponential growth rate of the rms of x0, fitted where it lies in LINEAR_RMS (the
    linear stage, above the noise floor and below the fingers); nan if fewer than 3 samples do:
    no transverse modulation has grown there (a planar front, or noise that decays)."""
    t, rms = np.asarray(t, float), np.asarray(rms, float)
    linear = (rms >= LINEAR_RMS[0]) & (rms <= LINEAR_RMS[1])
    return fit_slope(t[linear], rms[linear], log=True, t_from=-np.inf, min_points=3)


class FrontTracker:
    """The centroid of A+ per strip of y (the module's docstring).

    Parameters
    ----------
    domain : Domain
    mass : ndarray
        The lumped mass of each dof.
    strips : int, optional
        The strips in y (default: from the mesh).
    space : owned.Whole, optional
        A distributed mesh's ``Part``: ``mass`` is then zero on the ghosts, and the strips' sums
        are the ranks' together.
    """

    def __init__(self, domain: Domain, mass: np.ndarray, strips: int | None = None, space=WHOLE):
        x, y = domain.dof_coords
        x0, x1, y0, y1 = domain.bbox
        self.Lx = (x1 - x0) if "x" in domain.periodic else None
        self.x, self.x_origin = x - x0, x0
        self.strips = strips = strips or self.default_strips(domain)
        # + 1e-9: a node on a strip boundary (y = j Ly/strips, up to round-off) belongs to strip j
        self.strip = np.minimum(np.floor((y - y0) / (y1 - y0) * strips + 1e-9).astype(int), strips - 1)
        self.mass, self.space = mass, space
        if self.Lx is not None:  # the circular mean's weights: fixed for the mesh, used every step
            k = 2.0 * np.pi / self.Lx
            self._cos, self._sin = np.cos(k * self.x), np.sin(k * self.x)
        self.previous: np.ndarray | None = None  # unwrapped x0 of the last call

    @staticmethod
    def default_strips(domain: Domain) -> int:
        """Strips about two mean element sizes wide."""
        x0, x1, y0, y1 = domain.bbox
        h = np.sqrt(2.0 * (x1 - x0) * (y1 - y0) / domain.cells)
        return max(1, int((y1 - y0) / (2.0 * h)))

    def positions(self, A: np.ndarray) -> np.ndarray:
        """x0 per strip (nan where nothing is fluidized); updates the unwrapping state."""
        w = self.mass * np.maximum(A, 0.0)
        add = self.space.add
        total = add(np.bincount(self.strip, w, minlength=self.strips))
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.Lx is None:
                x0 = add(np.bincount(self.strip, w * self.x, minlength=self.strips)) / total
            else:
                k = 2.0 * np.pi / self.Lx
                z = (add(np.bincount(self.strip, w * self._cos, minlength=self.strips))
                     + 1j * add(np.bincount(self.strip, w * self._sin, minlength=self.strips)))
                x0 = np.mod(np.angle(z) / k, self.Lx)
                if self.previous is not None:
                    x0 = x0 + self.Lx * np.round((self.previous - x0) / self.Lx)
        x0 = np.where(total > 0, x0, np.nan)
        self.previous = np.where(np.isfinite(x0), x0, self.previous if self.previous is not None else np.nan)
        return x0 + self.x_origin

    def summary(self, A: np.ndarray) -> tuple[float, float]:
        x0 = self.positions(A)
        x0 = x0[np.isfinite(x0)]
        if len(x0) == 0:
            return float("nan"), float("nan")
        return float(x0.mean()), float(np.sqrt(np.mean((x0 - x0.mean()) ** 2)))


def _crossings(f, xs, inside, periodic, Lx):
    """Per line j of f (lines, n): the first zero crossing downhill of the line's maximum (searched
    cyclically if periodic), interpolated linearly between samples; nan where the line has no
    positive value, no crossing, or crosses outside the domain (``inside``)."""
    lines, n = f.shape
    return _sparse_crossings(np.arange(lines * n, dtype=np.int64), np.ascontiguousarray(f).ravel(), n, lines, xs,
                             inside, periodic, Lx)


@njit(cache=True)
def _sparse_crossings(rows, values, n, lines, xs, inside, periodic, Lx):
    """``_crossings`` of lines known by some of their samples: ``rows`` (ascending flat indices
    j n + i) and their ``values``; a sample not given counts as -1 (below zero). Exact when the
    given ones hold every positive sample and the one after each (``Rows.crossing_samples``)."""
    x0 = np.full(lines, np.nan)
    m, start = len(rows), 0
    while start < m:
        j = rows[start] // n
        end = start
        while end < m and rows[end] // n == j:
            end += 1
        k = start
        for q in range(start + 1, end):
            if values[q] > values[k]:
                k = q
        if values[k] > 0:
            col, p, i1, f1 = rows[k] % n, k, -1, -1.0
            for step in range(1, n if periodic else n - col):
                c = (col + step) % n
                q = p + 1 if p + 1 < end else start
                f1 = values[q] if rows[q] % n == c else -1.0
                if f1 <= 0:
                    i1 = c
                    break
                p = q
            if i1 >= 0 and inside[j, i1]:
                i0, f0 = (i1 - 1) % n, values[p]
                xa, xb = xs[i0], xs[i1]
                if periodic and xb < xa:
                    xb += Lx
                x0[j] = xa + f0 / (f0 - f1) * (xb - xa)
        start = end
    return x0


class FrontAnalysis:
    """The leading edge x0(y) of the avalanche and what is measured on it (paper Fig. 3).

    The P1 fields are sampled along ``lines`` horizontal lines y_j = y0 + j Ly/lines (shifted by
    half a spacing when y is not periodic) at spacing ``spacing`` (default: half the mesh size; on a
    structured mesh whose node rows are the lines, at the nodes). Where the lines are chains of
    mesh edges (structured and adapted rectangles), the samples interpolate along them
    (``row_sampling_matrix``); elsewhere each point is located. Along each line the front is
    the first point downhill of the line's maximum where the field falls below ``threshold``
    (field "A": A itself; field "h": h - h0), located by linear interpolation between samples
    (exact for a field linear between samples) and searched cyclically when x is periodic. x0 is
    unwrapped across the periodic boundary: each line's value is taken within Lx/2 of the
    previous call's (or of the lines' circular mean).

    Parameters
    ----------
    domain : Domain
    threshold : float
        The level that marks the front.
    field : str
        "A" or "h".
    h0 : float, optional
        The deposit (field "h").
    lines : int, optional
        The sampling lines (default: from the mesh).
    spacing : float, optional
        The samples' spacing along a line.
    sampler : callable, optional
        (domain, xs, y) -> (sampling, inside): a distributed mesh's sampling (``PieceSampler``).
    """

    def __init__(self, domain: Domain, threshold: float = 0.1, field: str = "A", h0: float | None = None,
                 lines: int | None = None, spacing: float | None = None, sampler=None):
        if field not in ("A", "h"):
            raise ValueError(f"front field must be 'A' or 'h', got {field!r}")
        if field == "h" and h0 is None:
            raise ValueError("a front in h needs the deposit depth h0")
        self.threshold, self.field, self.h0 = threshold, field, h0
        x0, x1, y0, y1 = domain.bbox
        size = np.sqrt(2.0 * (x1 - x0) * (y1 - y0) / domain.cells)
        self.lines = lines or self.default_lines(domain)
        self.Ly = y1 - y0
        # lines at y0 + j Ly/lines: the node rows of a structured mesh periodic in y
        self.y = y0 + (np.arange(self.lines) + (0.0 if "y" in domain.periodic else 0.5)) * self.Ly / self.lines
        spacing = spacing or 0.5 * size
        self.periodic = "x" in domain.periodic
        self.Lx = x1 - x0
        nxs = int(round(self.Lx / spacing))
        self.xs = np.linspace(x0, x1, nxs + 1)[: nxs if self.periodic else None]
        self.sample: Any = row_sampling_matrix(domain.mesh, self.y, self.xs) if sampler is None else None
        self._every: np.ndarray | None = None
        if sampler is not None:  # a distributed mesh's: each rank its points, ``inside`` the whole's
            self.sample, self.inside = sampler(domain, self.xs, self.y)
            self.inside = self.inside.reshape(self.lines, len(self.xs))
            self.previous = None
            return
        if self.sample is None:
            X, Y = np.meshgrid(self.xs, self.y)
            # keep the sample points strictly inside the mesh (probes need an element)
            pts = np.array([np.clip(X.ravel(), x0 + 1e-12 * self.Lx, x1 - 1e-12 * self.Lx), Y.ravel()])
            # lines may cross holes (obstacles) or leave a curved or converging chute: there the
            # fields sample as 0 (no avalanche) and m(y) skips the points
            self.sample = sampling_matrix(domain.mesh, pts, outside="zero")
        self.inside = (np.asarray(abs(self.sample).sum(1)).ravel() > 0).reshape(self.lines, len(self.xs))
        self.previous = None

    @staticmethod
    def default_lines(domain: Domain) -> int:
        """One line per mean element size across the slope (the node rows of a structured mesh)."""
        x0, x1, y0, y1 = domain.bbox
        size = np.sqrt(2.0 * (x1 - x0) * (y1 - y0) / domain.cells)
        return max(1, int(round((y1 - y0) / size)))

    def _lines(self, nodal: np.ndarray) -> np.ndarray:
        return (self.sample @ nodal).reshape(self.lines, len(self.xs))

    def positions(self, h_nodes: np.ndarray, A_nodes: np.ndarray) -> np.ndarray:
        """x0 on each line (nan where nothing exceeds the threshold), from nodal values on the
        unfolded mesh (``u[dof]``, or a VTU file's point data)."""
        nodal = A_nodes if self.field == "A" else h_nodes - self.h0
        if getattr(self.sample, "distributed", False):  # only the samples the search reads travel
            rows, values = self.sample.crossing_samples(nodal, self.threshold, len(self.xs), self.periodic)
            return self._unwrap(_sparse_crossings(rows, values, len(self.xs), self.lines, self.xs, self.inside,
                                                  self.periodic, self.Lx))
        f = (self._lines(nodal) - self.threshold).ravel()
        if self._every is None or len(self._every) != len(f):  # every sample's row, made once
            self._every = np.arange(len(f), dtype=np.int64)
        return self._unwrap(_sparse_crossings(self._every, f, len(self.xs), self.lines, self.xs, self.inside,
                                              self.periodic, self.Lx))

    def _unwrap(self, x0):
        if not self.periodic:
            return x0
        ok = np.isfinite(x0)
        if self.previous is not None and np.isfinite(self.previous).any():
            ref = np.where(np.isfinite(self.previous), self.previous, np.nanmean(self.previous))
        else:
            k = 2 * np.pi / self.Lx
            mean = np.angle(np.mean(np.exp(1j * k * x0[ok]))) / k if ok.any() else 0.0
            ref = np.full_like(x0, self.xs[0] + np.mod(mean - self.xs[0], self.Lx))
        x0 = x0 + self.Lx * np.round((ref - x0) / self.Lx)
        self.previous = np.where(ok, x0, self.previous if self.previous is not None else np.nan)
        return x0

    def spectrum(self, x0: np.ndarray):
        """(q, |x0_hat(q)|) for q = 2 pi k / Ly, k = 1 .. lines/2; x0_hat the Fourier amplitude
        of x0 - mean (a front x0 = X + a cos(q y) gives a at that q)."""
        d = x0 - np.nanmean(x0)
        d = np.where(np.isfinite(d), d, 0.0)
        Ly = self.Ly
        c = np.fft.rfft(d)[1: self.lines // 2 + 1] * 2.0 / self.lines
        if self.lines % 2 == 0 and len(c):
            c[-1] *= 0.5  # the Nyquist mode is counted once
        k = np.arange(1, len(c) + 1)
        return 2 * np.pi * k / Ly, np.abs(c)

    def dominant_wavenumber(self, x0: np.ndarray) -> float:
        q, a = self.spectrum(x0)
        return float(q[np.argmax(a)]) if len(q) else float("nan")

    def fingers(self, x0: np.ndarray, prominence: float = 1.0) -> int:
        """Number of tips: maxima of the (periodic in y) x0 standing out by ``prominence``. Lines
        without a front (the front broke there, or a bank) count as its deepest trough."""
        d = np.where(np.isfinite(x0), x0, np.nanmin(x0))
        n = len(d)
        peaks, _ = find_peaks(np.tile(d, 3), prominence=prominence)
        return int(np.sum((peaks >= n) & (peaks < 2 * n)))

    def mass_per_width(self, h_nodes: np.ndarray, h0: float) -> np.ndarray:
        """m(y) = int (h - h0) dx along each line (trapezoid over the samples)."""
        if getattr(self.sample, "distributed", False):  # the same sums, each rank its samples
            n = len(self.xs)
            if self.periodic:
                w = np.full(n, self.Lx / n)
            else:  # the trapezoid's weights
                w = np.zeros(n)
                d = np.diff(self.xs) / 2.0
                w[:-1] += d
                w[1:] += d
            return self.sample.line_sums(h_nodes, h0, w, self.inside.ravel())
        f = np.where(self.inside, self._lines(h_nodes) - h0, 0.0)
        if self.periodic:
            return f.sum(1) * (self.Lx / len(self.xs))
        return trapezoid(f, self.xs, axis=1)

    def observe(self, h_nodes, A_nodes, h0: float) -> tuple[dict, np.ndarray]:
        """(row, x0): mean and rms of x0, dominant q, fingers, mean and spread of m(y)."""
        x0 = self.positions(h_nodes, A_nodes)
        ok = np.isfinite(x0)
        m = self.mass_per_width(h_nodes, h0)
        mean = float(np.mean(x0[ok])) if ok.any() else float("nan")
        rms = float(np.sqrt(np.mean((x0[ok] - mean) ** 2))) if ok.any() else float("nan")
        return dict(x0_mean=mean, x0_rms=rms, x0_q_dominant=self.dominant_wavenumber(x0) if ok.any() else float("nan"),
                    fingers=self.fingers(x0) if ok.any() else 0, m_mean=float(m.mean()),
                    m_rms=float(m.std())), x0


def front_analysis_of(domain: Domain, settings, h0: float, adapter=None, threshold: float | None = None,
                      field: str | None = None, sampler=None) -> FrontAnalysis:
    """A run's leading-edge analysis on ``domain``: ``settings`` its [analysis] section; on an adaptive
    mesh (``adapter``) the lines and the spacing are the base mesh's, the same on every mesh;
    ``sampler``: a distributed adapted mesh's (``PieceSampler``)."""
    lines, spacing = settings.lines or None, None
    if adapter is not None:
        lines = lines or FrontAnalysis.default_lines(adapter.base)
        spacing = 0.5 * adapter.dx_fine
    return FrontAnalysis(domain, threshold or settings.front_threshold, field or settings.front_field, h0, lines,
                         spacing, sampler)
