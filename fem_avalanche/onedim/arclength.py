"""Pseudo-arclength continuation of the soliton family (Keller's method).

At fixed parameters the solitons form a curve z(s) = (h, A, V, h0)(s) of solutions of the
steady problem G(z) = 0 (``steady``: 2N + 1 equations in 2N + 2 unknowns). Continuation in a
natural parameter (m or h0) fails where that parameter turns; along the arclength s no point
is special. Each step predicts along the unit secant t of the last two points,
z_p = z_k + ds t, and corrects with Newton on

    G(z) = 0,    <t, z - z_p> = 0,

with <u, v> = sum_i w_i (u_h,i v_h,i + u_A,i v_A,i) + u_V v_V + u_h0 v_h0 (w: the lumped
mass, so the profile part is the L2 product). ds grows by 1.5 after a step that Newton takes
in a few iterations and halves after a failure. The trapped mass m = int (h - h0) dx is linear
in z, so a step can be aimed to land on a given m.
"""
from __future__ import annotations

import numpy as np

from ..progress import report
from .steady import Soliton, SolitonError, SolitonProblem, problem_for, resolve

__all__ = ["path", "to_mass"]

FIRST_STEP = 2e-2  # relative mass step of the first (natural) step, which gives the first secant
MAX_STEPS = 400
MAX_HALVINGS = 8
EASY_NEWTON = 5  # Newton residuals (iterations + 1) of a step after which ds grows
# A continuation whose target, at the mean relative pace (d ln m a step) of its last PACE_STEPS
# steps, needs more steps than it has left stops at once (the pace tends to grow: a lenient test).
PACE_STEPS = 10


def _problem(sol: Soliton) -> SolitonProblem:
    return problem_for(sol)


def _vector(sol: Soliton, x: np.ndarray | None = None) -> np.ndarray:
    """z = (h, A, V, h0) of ``sol``, interpolated onto the nodes ``x`` (a lengthened line)."""
    if x is None or (len(x) == len(sol.x) and np.array_equal(x, sol.x)):
        h, A = sol.h, sol.A
    else:
        h = np.interp(x, sol.x, sol.h, left=sol.h[0], right=sol.h0)
        A = np.interp(x, sol.x, sol.A, left=0.0, right=0.0)
    return np.concatenate([h, A, [sol.V, sol.h0]])


def path(start: Soliton, up: bool, m_target: float | None = None, grow: bool = False, lengthen=None):
    """Yield the solitons along the family from ``start``, m first increasing (``up``) or
    decreasing, by pseudo-arclength steps. ``m_target``: no step is aimed past this mass (the
    consumer stops there). ``grow``: ``lengthen(sol)`` is applied after every step (a longer line
    when the tail reaches the rear end). Raises SolitonError, with ``last``, when ds has been
    halved ``MAX_HALVINGS`` times."""
    fit = lengthen if grow else (lambda s: s)
    dm = (1.0 if up else -1.0) * FIRST_STEP * start.m
    if m_target is not None:
        dm = np.sign(dm) * min(abs(dm), abs(m_target - start.m))
    for _ in range(MAX_HALVINGS + 1):
        try:
            b = fit(resolve(start, mass=start.m + dm))
            break
        except SolitonError:
            dm *= 0.5
    else:
        raise SolitonError(f"no first step along the family from m = {start.m:.5g}", last=start)
    yield b
    a, ds = start, None
    for _ in range(MAX_STEPS):
        prob = _problem(b)
        w = np.concatenate([prob.mass, prob.mass, [1.0, 1.0]])
        za, zb = _vector(a, b.x), _vector(b)
        d = zb - za
        t = d / np.sqrt(d @ (w * d))
        ds = np.sqrt(d @ (w * d)) if ds is None else ds
        row_m = prob.mass_row()
        for _ in range(MAX_HALVINGS + 1):
            step = ds
            if m_target is not None and (row_m @ t) * (m_target - b.m) > 0:
                step = min(step, (m_target - b.m) / (row_m @ t))  # aim at m_target, not past it
            zp = zb + step * t
            try:
                c = prob.solve(np.maximum(zp[:prob.N], 1e-6), zp[prob.N:2 * prob.N], zp[-2], zp[-1],
                               constraint=(w * t, float((w * t) @ zp)))
                break
            except SolitonError:
                ds *= 0.5
        else:
            raise SolitonError(f"arclength continuation stalled at m = {b.m:.5g} (h0 = {b.h0:.5g}):"
                               f" no step of {ds:.2g} or more converges", last=b)
        c = fit(c)
        yield c
        if len(c.newton_residuals) <= EASY_NEWTON and step == ds:
            ds *= 1.5
        a, b = b, c
    raise SolitonError(f"arclength continuation took {MAX_STEPS} steps from m = {start.m:.5g}", last=b)


def to_mass(start: Soliton, m: float, grow: bool = False, lengthen=None, max_length: float | None = None) -> Soliton:
    """The soliton of trapped mass m on ``start``'s family, by pseudo-arclength steps (``path``)
    aimed at m, and Newton at fixed mass from the last one. Raises SolitonError, with ``last``,
    at a turning point of m before m is reached (on a coarse line the large branch has a
    spurious one) or when the steps stall; without it where m is out of reach: too many steps
    away at the pace so far, or (``max_length``, with ``grow``) on a line longer than that, the
    tail of a lengthened line growing in proportion to m."""
    if abs(m - start.m) <= 1e-9 * m:
        return start
    up, prev, masses = m > start.m, start, [start.m]
    for cur in path(start, up, m_target=m, grow=grow, lengthen=lengthen):
        report("soliton", f"m = {cur.m:.5g}: V = {cur.V:.5g}, h0 = {cur.h0:.5g}")
        masses.append(cur.m)
        if len(masses) > PACE_STEPS and cur.m > 0:  # a target out of reach stops now, not after hours
            pace = abs(np.log(masses[-1] / masses[-1 - PACE_STEPS])) / PACE_STEPS  # relative: steps grow with m
            needed = abs(np.log(m / cur.m)) / max(pace, 1e-300)
            if needed > MAX_STEPS - len(masses):
                raise SolitonError(f"m = {m:g} is out of reach from m = {cur.m:.5g}: at the pace of the last"
                                   f" {PACE_STEPS} steps ({100 * pace:.2g}% of m a step) it needs about"
                                   f" {needed:.0f} more steps, more than the {MAX_STEPS - len(masses)} left of the"
                                   f" {MAX_STEPS} a continuation may take")
        length = cur.x[-1] - cur.x[0]
        if grow and max_length and m > cur.m and length > start.x[-1] - start.x[0] \
                and length * m / cur.m > 2.0 * max_length:  # lengthened: the line fits the tail
            raise SolitonError(f"m = {m:g} is out of reach: the line at m = {cur.m:.5g} is {length:.0f} grains"
                               f" long, so m = {m:g} needs about {length * m / cur.m:.2g}, more than the"
                               f" {max_length:g} a line may have")
        if abs(cur.m - m) <= 1e-3 * m or (cur.m - m) * (prev.m - m) <= 0:
            sol = resolve(cur, mass=m)
            return lengthen(sol) if grow else sol
        if (cur.m > prev.m) != up:
            raise SolitonError(f"the family turns back in m at m = {prev.m:.5g} (h0 = {prev.h0:.5g}) before"
                               f" reaching {m:g}: a turning point of m on this line", last=prev)
        prev = cur
    raise AssertionError("unreachable: path ends by raising")
