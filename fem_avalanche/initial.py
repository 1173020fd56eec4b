"""Initial conditions: a flat deposit h0 with a stripe of extra height dh along y, fluidized.

    s(x)  = (tanh((x - xc + w/2) / e) - tanh((x - xc - w/2) / e)) / 2     (smoothed box)
    h     = (h0 + dh s(x)) (1 + noise xi_h),    A = A0 s(x) (1 + noise xi_A)

with xi uniform in [-1, 1], drawn per dof from ``seed``. On a periodic x-axis the box is wrapped
(the distance to the stripe centre is taken modulo Lx).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import Domain


@dataclass
class Initial:
    h0: float = 2.285
    dh: float = 2.0
    width: float = 20.0
    x_center: float = 20.0
    A0: float = 1.0
    edge: float = 1.0
    noise: float = 0.0
    seed: int = 0

    def __post_init__(self):
        if not self.h0 > 0:
            raise ValueError(f"initial.h0 must be > 0 (layer thickness), got {self.h0}")
        if not self.h0 + min(self.dh, 0.0) > 0:
            raise ValueError(f"initial.dh = {self.dh} makes the stripe thickness h0 + dh <= 0")
        for name in ("width", "edge"):
            if not getattr(self, name) > 0:
                raise ValueError(f"initial.{name} must be > 0, got {getattr(self, name)}")
        if self.A0 < 0:
            raise ValueError(f"initial.A0 must be >= 0, got {self.A0}")
        if not 0 <= self.noise < 1:
            raise ValueError(f"initial.noise must be in [0, 1), got {self.noise}")

    def stripe(self, x: np.ndarray, Lx: float | None) -> np.ndarray:
        d = x - self.x_center
        if Lx is not None:
            d = (d + 0.5 * Lx) % Lx - 0.5 * Lx
        return 0.5 * (np.tanh((d + 0.5 * self.width) / self.edge) - np.tanh((d - 0.5 * self.width) / self.edge))

    def __call__(self, domain: Domain) -> np.ndarray:
        """u0 = (h, A) on the dofs of the domain."""
        x = domain.dof_coords[0]
        x0, x1, _, _ = domain.bbox
        s = self.stripe(x - x0, (x1 - x0) if "x" in domain.periodic else None)
        rng = np.random.default_rng(self.seed)
        xi = rng.uniform(-1.0, 1.0, size=(2, len(x)))
        h = (self.h0 + self.dh * s) * (1.0 + self.noise * xi[0])
        A = self.A0 * s * (1.0 + self.noise * xi[1])
        return np.concatenate([h, A])
