"""The automatic resolution of a soliton: refine its line until V, m (or h0) and h_max stop changing.

Each level halves the spacing (``soliton.refine_once``). The changes of a second-order scheme
fall by 4 a level; where they stop falling the line has reached its floor, and refining on only
costs time and memory, so the resolution stops there and says so.
"""
from __future__ import annotations

import numpy as np

from ..progress import report
from .soliton import MAX_REFINED_NODES, reach, refine_once
from .steady import Soliton, SolitonError

# The finest front spacing (grains). A change that falls by less than half from one level to the
# next, below STALL_BELOW or twice running, is the line's floor.
MIN_FRONT_DX, STALL_BELOW = 1e-3, 1e-5


def _unreached(tol: float, why: str) -> SolitonError:
    return SolitonError(f"the resolution did not reach the tolerance {tol:g}: {why}; give a larger tolerance, or"
                        " dx and dx_front explicitly")


def resolved(sol: Soliton, fixed_mass: bool, tol: float = 1e-3) -> tuple[Soliton, dict]:
    """Refine (``refine_once``) until V, m (or h0 at fixed mass) and h_max change by less than
    ``tol`` (relative) from one level to the next. Returns the finest soliton and the error
    estimate: Richardson's |Q_k - Q_k-1| / 3 for second order, relative, of each quantity."""
    names = ("V", "h0" if fixed_mass else "m", "h_max")
    levels, changes = [sol], []
    while True:
        d = np.diff(levels[-1].x)
        report("soliton", f"level {len(levels)}: dx = {np.max(d):g}, front {np.min(d):g}, {len(levels[-1].x)} nodes:"
                           f" V = {levels[-1].V:.7g}, m = {levels[-1].m:.7g}, h_max = {levels[-1].h_max:.6g}")
        if len(levels) >= 2:
            a, b = levels[-2], levels[-1]
            change = {k: abs(getattr(b, k) / getattr(a, k) - 1) for k in names}
            if max(change.values()) < tol:
                return b, dict(tolerance=tol, levels=len(levels), error_estimate={k: c / 3 for k, c in change.items()},
                               change={k: c for k, c in change.items()})
            changes.append(max(change.values()))
            slow = [c > 0.5 * p for p, c in zip(changes, changes[1:])]  # levels that did not halve the change
            if slow and slow[-1] and (changes[-1] < STALL_BELOW or len(slow) >= 2 and slow[-2]):
                raise _unreached(tol, f"the change stopped falling at {changes[-1]:.2g} ({len(b.x)} nodes)")
        last = levels[-1]
        if 0.5 * float(np.min(np.diff(last.x))) < MIN_FRONT_DX:
            raise _unreached(tol, f"the front's spacing would fall below {MIN_FRONT_DX:g} grains (the last change"
                                  f" {changes[-1] if changes else float('nan'):.2g})")
        try:
            try:
                levels.append(refine_once(last, fixed_mass))
            except SolitonError as exc:
                if not fixed_mass or len(last.x) * 2 > MAX_REFINED_NODES:
                    raise
                # Newton from the interpolated profile of a large soliton can stall (at m = 300, Fig. 3
                # parameters, at the toe ahead of the front); continuation on the finer line does not
                d = np.diff(last.x)
                report("soliton", f"refining m = {last.m:.5g} directly failed ({exc});"
                                  " continuing in m on the finer line")
                levels.append(reach(last.params, m=last.m, dx=0.5 * float(d.max()), x_min=None,
                                    dx_front=0.5 * float(d.min())))
        except SolitonError as exc:
            raise SolitonError(f"the resolution did not reach the tolerance {tol:g} in V, m and h_max ({exc});"
                               " give dx and dx_front explicitly") from None
