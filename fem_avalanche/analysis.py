"""Front diagnostics computed during a run.

x0(y): in each strip of y (width about two mesh sizes) the centroid of the fluidized material,
    x0 = int x A+ dx / int A+ dx,
taken on the circle (argument of int A+ exp(2 pi i x / Lx)) when x is periodic, and unwrapped in
time so that x0 keeps increasing as the avalanche passes through the periodic domain again and
again. front_x_mean / front_x_rms are the mean over y and the rms deviation from it: a straight
front has rms 0, a bulging one a growing rms.
"""
from __future__ import annotations

import numpy as np

from .mesh import Domain


class FrontTracker:
    def __init__(self, domain: Domain, mass: np.ndarray, strips: int | None = None):
        x, y = domain.dof_coords
        x0, x1, y0, y1 = domain.bbox
        self.Lx = (x1 - x0) if "x" in domain.periodic else None
        self.x, self.x_origin = x - x0, x0
        if strips is None:
            h = np.sqrt(2.0 * (x1 - x0) * (y1 - y0) / domain.mesh.t.shape[1])
            strips = max(1, int((y1 - y0) / (2.0 * h)))
        self.strips = strips
        self.strip = np.minimum(((y - y0) / (y1 - y0) * strips).astype(int), strips - 1)
        self.mass = mass
        self.previous: np.ndarray | None = None  # unwrapped x0 of the last call

    def positions(self, A: np.ndarray) -> np.ndarray:
        """x0 per strip (nan where nothing is fluidized); updates the unwrapping state."""
        w = self.mass * np.maximum(A, 0.0)
        total = np.bincount(self.strip, w, minlength=self.strips)
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.Lx is None:
                x0 = np.bincount(self.strip, w * self.x, minlength=self.strips) / total
            else:
                k = 2.0 * np.pi / self.Lx
                z = (np.bincount(self.strip, w * np.cos(k * self.x), minlength=self.strips)
                     + 1j * np.bincount(self.strip, w * np.sin(k * self.x), minlength=self.strips))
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
