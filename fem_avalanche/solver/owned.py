"""A vector's owned entries and the reductions over them: ``WHOLE``, one process holding every dof.

The stepper and the assembly sum, compare and measure vectors only through these calls, so that
the same code runs on a distributed mesh, where ``distributed.Part`` takes a rank's owned entries
and combines the ranks' results.
"""
from __future__ import annotations

import numpy as np


class Whole:
    """One process holds every dof: the owned entries are all of them, the reductions numpy's."""

    distributed = False

    def own(self, x: np.ndarray) -> np.ndarray:
        """The owned entries of a vector of the dofs (n) or of h and A (2n): all of them."""
        return x

    def sum(self, x) -> float:
        return float(np.sum(x))

    def max(self, x) -> float:
        return float(np.max(x))

    def min(self, x) -> float:
        return float(np.min(x))

    def norm(self, x) -> float:
        return float(np.linalg.norm(x))

    def add(self, a: np.ndarray) -> np.ndarray:
        """The ranks' arrays a, summed entry by entry: a itself on one process."""
        return a

    def all(self, flag) -> bool:
        return bool(flag)



WHOLE = Whole()
