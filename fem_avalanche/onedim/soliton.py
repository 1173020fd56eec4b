"""Travelling solitons: routes to the steady problem (``steady``) for given h0 or trapped mass m.

``find_soliton`` relaxes (``relaxation.relax``) and solves; ``family`` and ``continue_h0``
continue in h0, ``soliton_with_mass`` in m (through the fold of h0(m)), ``continue_parameters``
in the model's parameters at fixed m, and ``reach`` tries these routes in turn. The steady
problem itself, Eqs. (7)-(8) on a line, is in ``steady``.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import trapezoid

from ..config.settings import Parameters, SchemeSettings
from ..constants import H0, LINE_X_MIN
from ..progress import report
from .arclength import to_mass
from .relaxation import relax
from .steady import Soliton, SolitonError, SolitonProblem, problem_for, resolve

__all__ = ["Soliton", "SolitonError", "SolitonProblem", "resolve", "relax", "find_soliton", "line_mesh",
           "continue_h0", "family", "soliton_with_mass", "velocity_slope", "continue_parameters", "reach",
           "tail", "ahead", "lengthened", "refine_once", "front_band"]


def find_soliton(params: Parameters, h0: float, dx: float = 0.25, x_min: float = LINE_X_MIN,
                 x_max: float = 30.0, guess=None, t_relax: float = 20.0, mass: float | None = None,
                 dx_front: float | None = None, keep_phase: bool = False, band=None,
                 at_h0: bool = True, scheme: SchemeSettings | None = None) -> Soliton:
    """The soliton on deposit h0: relax in the co-moving frame (or take ``guess`` = (x, h, A, V)),
    then Newton on the steady problem.

    The relaxation is short (``t_relax``): long enough for the stripe to take a soliton's shape,
    not for the slow selection of the trapped mass (relaxation time ~10^3), so the relaxed
    profile is still transient (h behind != h0). Newton at fixed h0 often stalls from it; with
    the trapped mass prescribed and h0 free it converges (on both branches of h0(m)), and
    continuation in h0 then brings that soliton to the requested h0. The member found is the
    one connected to the stripe's mass (40): at h0 = 2.285 the small-m member (m = 29), below
    the fold of h0(m). The large-m member of the same h0, the one a long run selects, is reached
    by ``soliton_with_mass``.

    Newton starts on the guess's spacing (the relaxation's is 0.5) and the mesh is halved down
    to ``dx``, each level starting from the one before (a fine mesh is out of Newton's reach
    from a coarse profile); a given guess is solved at fixed h0 directly, or at the trapped mass
    ``mass`` (h0 free, starting from h0) if that is given (more robust near a fold).
    ``dx_front``: finer spacing in the band around the front (``line_mesh``; ``band``, default
    ``FRONT_BAND``), reached by halving.
    The phase condition is A(0) = max A / 2, or the guess's own A(0) with ``keep_phase``.
    ``at_h0`` False: the relaxed soliton is returned at its own deposit (h0 is then only where
    the relaxation starts: a start for continuation in m, which needs no particular h0).
    ``scheme``: the discretization's rules (``SchemeSettings``; default: the lumped scheme, ``steady.LINE_SCHEME``).

    Parameters
    ----------
    params : Parameters
    h0 : float
        The deposit (at ``at_h0``; else where the relaxation starts).
    dx : float
        The finest spacing of the line.
    x_min, x_max : float
        The line's ends in the co-moving frame (the front near 0).
    guess : (x, h, A, V), optional
        A start instead of the relaxation.
    t_relax : float
        How long the stripe relaxes.
    mass : float, optional
        Solve at this trapped mass, h0 free.
    dx_front : float, optional
        The spacing in the band around the front.
    keep_phase : bool
        Keep the guess's A(0) as the phase condition.
    band : (float, float), optional
        The front band (default ``FRONT_BAND``).
    at_h0 : bool
        Continue the relaxed soliton to h0 (False: at its own deposit).
    scheme : SchemeSettings, optional
        The line's rules.

    Returns
    -------
    Soliton
    """
    relaxed = guess is None
    if relaxed:
        guess = relax(params, h0, dx=0.5, x_min=x_min, x_max=x_max, t_relax=t_relax)
    levels = [dx]
    coarse = float(np.median(np.diff(guess[0])))
    while levels[0] < coarse - 1e-12:
        levels.insert(0, min(coarse, 2.0 * levels[0]))
    fronts: list[float | None] = [None] * len(levels)
    if dx_front is not None and dx_front < dx:  # then refine the front band, halving its spacing
        f = dx
        while f > dx_front * (1 + 1e-12):
            f = max(dx_front, 0.5 * f)
            levels.append(dx)
            fronts.append(f)
    sol = None
    for level, front in zip(levels, fronts):
        xg, hg, Ag, Vg = guess if sol is None else (sol.x, sol.h, sol.A, sol.V)
        x = line_mesh(x_min, x_max, level, front, band=band or FRONT_BAND)
        h = np.interp(x, xg, hg, left=hg[0], right=h0)
        A = np.interp(x, xg, Ag, left=0.0, right=0.0)
        if sol is not None:
            a_phase = sol.A[np.argmin(np.abs(sol.x))]
        else:  # keep_phase: the guess's own (another asks Newton to shift a large soliton: it stalls)
            a_phase = float(np.interp(0.0, xg, Ag)) if keep_phase else 0.5 * float(np.max(Ag))
        A[np.argmin(np.abs(x))] = a_phase
        problem = SolitonProblem(params, x, a_phase, scheme)
        if sol is None and relaxed:
            sol = problem.solve(h, A, Vg, h0, mass=float(trapezoid(h - h0, x)))
            sol = continue_h0(sol, h0) if at_h0 else sol
        else:
            sol = problem.solve(h, A, Vg, h0 if sol is None else sol.h0, mass=mass)
    assert sol is not None  # levels holds dx at least
    return sol


FRONT_BAND = (-10.0, 5.0)
BAND_MARGIN = 5.0


def front_band(sol: Soliton) -> tuple[float, float]:
    """FRONT_BAND, widened to cover the steep part of h (|h_x| above 5% of its peak) with a
    margin: the shock of a large soliton lies ahead of the phase point (x = 4-7 at m = 300 with
    the Fig. 3 parameters)."""
    xm = 0.5 * (sol.x[1:] + sol.x[:-1])
    hx = np.abs(np.diff(sol.h) / np.diff(sol.x))
    steep = xm[hx > 0.05 * hx.max()]
    return (min(FRONT_BAND[0], float(steep.min()) - BAND_MARGIN), max(FRONT_BAND[1], float(steep.max()) + BAND_MARGIN))


def band_of(x: np.ndarray) -> tuple[float, float]:
    """The band of finest spacing of a line from ``line_mesh``."""
    d = np.diff(x)
    fine = np.flatnonzero(d <= d.min() * (1 + 1e-6))
    return float(x[fine[0]]), float(x[fine[-1] + 1])


def line_mesh(x_min: float, x_max: float, dx: float, dx_front: float | None = None,
              band=FRONT_BAND, growth: float = 1.1) -> np.ndarray:
    """Nodes on [x_min, x_max] with a node at x = 0: spacing dx, or dx_front inside ``band``
    around the front, growing from there by at most ``growth`` per cell up to dx."""
    if dx_front is None or dx_front >= dx:
        x = np.linspace(x_min, x_max, int(round((x_max - x_min) / dx)) + 1)
        return x - x[np.argmin(np.abs(x))]
    sides = []
    for end, edge in ((x_max, band[1]), (-x_min, -band[0])):
        pts, step, pos = [0.0], dx_front, 0.0
        while pos < end - 1e-9:
            step = dx_front if pos < edge else min(dx, step * growth)
            pos = min(pos + step, end) if end - pos - step > 0.3 * step else end
            pts.append(pos)
        sides.append(np.array(pts))
    right, left = sides
    return np.concatenate([-left[:0:-1], right])


def continue_h0(sol: Soliton, h0: float) -> Soliton:
    """The soliton on deposit h0 connected to ``sol`` by continuation in h0 (see ``family``)."""
    if abs(sol.h0 - h0) <= 1e-12 * h0:
        return sol
    fam = family(sol, [h0])
    hit = [s for s in fam if abs(s.h0 - h0) <= 1e-12 * h0]
    if not hit:
        reach = min(fam, key=lambda s: abs(s.h0 - h0))
        raise SolitonError(f"no soliton on h0 = {h0:g} connected to the one at h0 = {sol.h0:.4g} (m = {sol.m:.4g}):"
                           f" continuation in h0 stopped at h0 = {reach.h0:.4g} (a fold of h0(m), or the end"
                           " of the family)")
    return hit[0]


def family(start: Soliton, h0_values, max_halvings: int = 6) -> list[Soliton]:
    """Natural-parameter continuation in h0 from ``start``, outward on each side: a secant
    predictor from the last two members, Newton, and the step halved when Newton fails. A side
    ends where no soliton is found any more (e.g. past a fold of h0(m)); the members found are
    returned sorted by h0.

    Parameters
    ----------
    start : Soliton
    h0_values : array_like
        The deposits.
    max_halvings : int
        Failed steps in a row after which a side ends.

    Returns
    -------
    list of Soliton
    """
    found = [start]
    values = np.asarray(sorted(h0_values), float)
    for side in (values[values > start.h0], values[values < start.h0][::-1]):
        path = [start]
        for target in side:
            step, ok = target - path[-1].h0, True
            while ok and abs(target - path[-1].h0) > 1e-12:
                prev = path[-1]
                step = np.sign(target - prev.h0) * min(abs(step), abs(target - prev.h0))
                if abs(step) < 1e-9 < abs(target - prev.h0):  # the steps shrink into a fold of h0(m)
                    ok = False
                    break
                for _ in range(max_halvings + 1):
                    h, A, V = prev.h, prev.A, prev.V
                    if len(path) > 1:  # secant predictor in h0
                        q = path[-2]
                        w = step / (prev.h0 - q.h0)
                        h, A, V = h + w * (h - q.h), A + w * (A - q.A), V + w * (V - q.V)
                    try:
                        path.append(resolve(prev, h0=prev.h0 + step, guess=(np.maximum(h, 1e-6), A, V)))
                        break
                    except SolitonError:
                        step *= 0.5
                else:
                    ok = False
            if not ok:
                break
            found.append(path[-1])
    return sorted(found, key=lambda s: s.h0)


TAIL_TOL = 1e-5  # A and h - h0 at the rear end, relative to their peaks: the tail fits the line
MAX_TAIL = 20_000.0  # the longest line (x_max - x_min) that lengthening grows to


def tail(sol: Soliton) -> float:
    """What of the soliton reaches the rear end of its line: max(A(x_min) / max A,
    |h(x_min) - h0| / (h_max - h0))."""
    return float(max(sol.A[0] / max(sol.A.max(), 1e-300), abs(sol.h[0] - sol.h0) / max(sol.h_max - sol.h0, 1e-12)))


AHEAD_BAND = 10.0  # the stretch before x_max whose A is checked: the toe must not reach it


def ahead(sol: Soliton) -> float:
    """What of the soliton reaches the front end of its line: max A over the last AHEAD_BAND
    before x_max, over max A (ahead of the toe A falls off exponentially: 1e-12 of its peak 10
    grains ahead at m = 211, Fig. 1 parameters)."""
    return float(sol.A[sol.x >= sol.x[-1] - AHEAD_BAND].max() / max(sol.A.max(), 1e-300))


def lengthened(sol: Soliton, tol: float = TAIL_TOL) -> Soliton:
    """The same soliton (same mass) on a line grown behind, x_min x 1.5 at a time, until its tail
    is below ``tol`` (``tail``), and ahead, x_max x 1.5, until A near x_max is (``ahead``); the
    spacings of the line are kept."""
    while tail(sol) > tol or ahead(sol) > tol:
        x_min = 1.5 * float(sol.x[0]) if tail(sol) > tol else float(sol.x[0])
        x_max = 1.5 * float(sol.x[-1]) if ahead(sol) > tol else float(sol.x[-1])
        if x_max - x_min > MAX_TAIL:
            raise SolitonError(f"the soliton does not fit a line of {MAX_TAIL:g} (A or h - h0 at the rear"
                               f" end: {tail(sol):.1e} of the peak, A ahead: {ahead(sol):.1e})")
        report("soliton", f"lengthening the line to [{x_min:g}, {x_max:g}] (tail {tail(sol):.1e} at {sol.x[0]:g},"
                           f" A ahead {ahead(sol):.1e})")
        d = np.diff(sol.x)
        dx, dxf = float(np.max(d)), float(np.min(d))
        x = line_mesh(x_min, x_max, dx, dxf if dxf < 0.99 * dx else None, band=band_of(sol.x))
        h = np.interp(x, sol.x, sol.h, left=sol.h[0], right=sol.h0)
        A = np.interp(x, sol.x, sol.A, left=0.0, right=0.0)
        phase = float(sol.A[np.argmin(np.abs(sol.x))])  # the same phase condition: the same soliton
        try:
            sol = problem_for(sol, x=x, a_phase=phase).solve(h, A, sol.V, sol.h0, mass=sol.m)
        except SolitonError as exc:
            raise SolitonError(f"lengthening the line to [{x_min:g}, {x_max:g}] at m = {sol.m:.5g} failed ({exc})"
                               + ("; give the line's rear end, x_min" if x_min < sol.x[0] else "")) from None
    return sol


def soliton_with_mass(params: Parameters, m: float, h0_guess: float = H0, dx: float = 0.25,
                      x_min: float = LINE_X_MIN, start: Soliton | None = None,
                      grow: bool = False, scheme: SchemeSettings | None = None) -> Soliton:
    """The soliton of trapped mass m: find the one on h0_guess (or take ``start``), then
    follow the family to m by pseudo-arclength continuation (``arclength.to_mass``): this passes
    the fold of h0(m), where continuation in h0 stops, and reports a turning point of m (raised
    with ``last``, the soliton before it). ``grow``: lengthen the line whenever the tail reaches
    its rear end (``lengthened``). ``scheme``: as in ``find_soliton`` (a given ``start`` keeps its own).

    Parameters
    ----------
    params : Parameters
    m : float
        The trapped mass int (h - h0) dx.
    h0_guess : float
        The deposit the search starts on.
    dx : float
        The line's spacing.
    x_min : float
        The line's rear end.
    start : Soliton, optional
        A soliton to continue from instead.
    grow : bool
        Lengthen the line as the tail needs.
    scheme : SchemeSettings, optional
        The line's rules.

    Returns
    -------
    Soliton
    """
    if not m > 0:
        raise ValueError(f"the trapped mass m must be > 0, got {m}")
    sol = start if start is not None else find_soliton(params, h0_guess, dx=dx, x_min=x_min, at_h0=False,
                                                                  scheme=scheme)
    try:
        if sol.params != params:  # e.g. rounding at the end of continue_parameters: at the start's mass
            sol = resolve(sol, params, mass=sol.m)
        return to_mass(sol, m, grow=grow, lengthen=lengthened, max_length=MAX_TAIL)
    except SolitonError as exc:
        raise SolitonError(f"no soliton of mass {m:g} reached from m = {sol.m:.4g} (h0 = {sol.h0:.4g}): {exc}",
                           last=exc.last) from None


def velocity_slope(fam: list[Soliton]) -> np.ndarray:
    """V_m = dV/dm along a family (second-order differences in m; the members sorted by m).

    Parameters
    ----------
    fam : list of Soliton
        The family (with fewer than two members, nan).

    Returns
    -------
    ndarray
        V_m at each member, in the order given.
    """
    m = np.array([s.m for s in fam])
    V = np.array([s.V for s in fam])
    if len(fam) < 2:
        return np.full(len(fam), np.nan)
    o = np.argsort(m)
    out = np.empty(len(fam))
    out[o] = np.gradient(V[o], m[o])
    return out


MIN_PARAMETER_STEP = 1e-4  # of the way: a homotopy crawling below it has met a fold (no soliton beyond)


def continue_parameters(sol: Soliton, target: Parameters, max_halvings: int = 12) -> Soliton:
    """Homotopy in (alpha, phi, delta0, beta) from ``sol.params`` to ``target`` at the fixed
    trapped mass of ``sol`` (h0 free): the route to parameter sets where no first guess is at
    hand. The step grows by 1.5 after a success and halves after a failure; it stops (SolitonError)
    after ``max_halvings`` failures in a row or where the step falls below ``MIN_PARAMETER_STEP``.

    Parameters
    ----------
    sol : Soliton
    target : Parameters
    max_halvings : int

    Returns
    -------
    Soliton
        The soliton at ``target`` of ``sol``'s trapped mass.
    """
    p0, m = sol.params, sol.m
    names = ("alpha", "phi", "delta0", "beta")
    s, ds = 0.0, 0.1
    halvings = 0
    while s < 1.0 - 1e-12:
        ds = min(ds, 1.0 - s)
        q = Parameters(**{k: (1 - s - ds) * getattr(p0, k) + (s + ds) * getattr(target, k) for k in names})
        try:
            sol = resolve(sol, q, mass=m)
            s, ds, halvings = s + ds, 1.5 * ds, 0
            report("soliton", f"{s:.3g} of the way to the parameters: V = {sol.V:.5g}, h0 = {sol.h0:.5g}")
        except SolitonError:
            ds, halvings = 0.5 * ds, halvings + 1
            if halvings > max_halvings or ds < MIN_PARAMETER_STEP:
                raise SolitonError(f"parameter continuation stalled at {s:.3f} of the way from {p0} to {target}"
                                   f" (m = {m:.4g}; the last soliton reached: {sol.params}, a fold beyond which"
                                   " this mass has none)") from None
    return sol


ANCHOR_MASS = 60.0  # a soliton reached from the stripe at the Fig. 3 parameters, and refined, without trouble
STALL_REFINEMENTS = 3  # refinements of the start where continuation in m turns back (a coarse line's turning point)


def reach(params: Parameters, h0: float | None = None, m: float | None = None, dx: float = 0.25,
          x_min: float | None = LINE_X_MIN, dx_front: float | None = None,
          scheme: SchemeSettings | None = None) -> Soliton:
    """The soliton at ``params`` on deposit h0, or of trapped mass m, by the first route that works:

    1. directly: relaxation at these parameters at dx = 0.5, refined to ``dx`` (and
       ``dx_front`` at the front) by mesh sequencing, then (given m) continued in m on the
       fine line;
    2. from the anchor: the Fig. 3-parameter soliton of mass 60, continued in the parameters at
       that mass (``continue_parameters``), refined there, then continued on the fine mesh in m
       (to m) or in h0 (to h0). Mesh sequencing of a large-m soliton (steep front) can fail
       where continuation on the fine mesh does not.

    Where the continuation in m turns back or stalls (a spurious turning point on a line too
    coarse for the front), its start is refined and it runs again (``_to_mass``).

    ``x_min`` None: the line starts at -120 and is lengthened whenever the soliton's tail reaches
    its rear end (``lengthened``). Each stage is reported (``progress.report``). ``scheme``: the
    discretization's rules (``SchemeSettings``; default: the lumped scheme, ``steady.LINE_SCHEME``).

    Parameters
    ----------
    params : Parameters
    h0, m : float
        Exactly one: the deposit, or the trapped mass.
    dx : float
        The line's spacing.
    x_min : float or None
        The line's rear end (None: lengthened as needed).
    dx_front : float, optional
        The spacing at the front.
    scheme : SchemeSettings, optional
        The line's rules.

    Returns
    -------
    Soliton
    """
    if (h0 is None) == (m is None):
        raise ValueError("give exactly one of h0 and m")
    grow = x_min is None
    x_min = LINE_X_MIN if x_min is None else x_min

    def fit(sol):
        return lengthened(sol) if grow else sol
    coarse = max(dx, 0.5)
    fine = dx < coarse or dx_front is not None
    errors = []

    def refined(sol, mass):
        d = np.diff(sol.x)
        if not fine or (d.max() <= dx * (1 + 1e-9) and d.min() <= (dx_front or dx) * (1 + 1e-9)):
            return sol  # already as fine (a continuation that stalled refined it)
        report("soliton", f"refining to dx = {dx:g}" + (f", dx_front = {dx_front:g}" if dx_front else "")
            + f" at m = {sol.m:.4g}")
        return find_soliton(params, sol.h0, dx=dx, x_min=float(sol.x[0]) if grow else x_min,
                            guess=(sol.x, sol.h, sol.A, sol.V), mass=mass, dx_front=dx_front,
                            band=front_band(sol), scheme=scheme)

    try:
        report("soliton", "route 1: relaxing the stripe at these parameters"
               + (f", then continuing in m to {m:g}" if m else ""))
        if h0 is not None:
            return fit(refined(fit(find_soliton(params, h0, dx=coarse, x_min=x_min, scheme=scheme)), None))
        assert m is not None  # exactly one of h0 and m
        sol = fit(find_soliton(params, H0, dx=coarse, x_min=x_min, at_h0=False, scheme=scheme))
        return _to_mass(fit(refined(sol, sol.m)), m, grow)
    except SolitonError as exc:
        errors.append(f"directly: {exc}")
    try:
        report("soliton", f"route 2: from the Fig. 3 parameters at m = {ANCHOR_MASS:g}, continued in the parameters")
        sol = soliton_with_mass(Parameters(), ANCHOR_MASS, dx=coarse, x_min=x_min, scheme=scheme)
        sol = fit(refined(continue_parameters(sol, params), ANCHOR_MASS))
        report("soliton", f"continuing in {'m to ' + format(m, 'g') if m is not None else 'h0 to ' + format(h0, 'g')}"
            " on this mesh")
        if h0 is not None:
            return fit(continue_h0(sol, h0))
        assert m is not None
        return _to_mass(sol, m, grow)
    except SolitonError as exc:
        errors.append(f"via the Fig. 3 parameters: {exc}")
    raise SolitonError("no soliton reached. " + " | ".join(errors))


def _to_mass(sol: Soliton, m: float, grow: bool) -> Soliton:
    """``soliton_with_mass`` from ``sol``; where the family turns back in m or the steps stall
    (on a coarse line the large branch has a spurious turning point of m: near m = 246 at
    dx = 0.5 with the Fig. 3 parameters), ``sol`` is refined (``refine_once``: a small soliton
    refines where a large one, with its steep front, does not) and the continuation runs again
    on the finer line, up to ``STALL_REFINEMENTS`` times."""
    for attempt in range(STALL_REFINEMENTS + 1):
        try:
            return soliton_with_mass(sol.params, m, start=sol, grow=grow)
        except SolitonError as exc:
            if exc.last is None or attempt == STALL_REFINEMENTS:
                raise
            d = np.diff(sol.x)
            report("soliton", f"continuation stopped at m = {exc.last.m:.5g} on dx = {d.max():g} (front {d.min():g}):"
                f" refining the start (m = {sol.m:.4g}) and continuing again")
            sol = refine_once(sol, fixed_mass=True)
    raise AssertionError("unreachable")


# The largest line solved: the bordered direct solves' memory grows with the square of the nodes
# (0.55 GB at 7 500, 1.3 GB at 15 000; 75 000 exhausted 24 GB).
MAX_REFINED_NODES = 40_000


def refine_once(sol: Soliton, fixed_mass: bool) -> Soliton:
    """The same soliton with the spacing halved: behind (down to 1/16) and in the front band.
    Newton runs at the soliton's mass (at fixed h0 it stalls from the coarse profile of a large
    soliton), then, if h0 is what is held, moves to the same h0 on the fine line."""
    d = np.diff(sol.x)
    dx, front = float(np.max(d)), float(np.min(d))
    if len(sol.x) * 2 > MAX_REFINED_NODES:
        raise SolitonError(f"refining further would exceed {MAX_REFINED_NODES} nodes on the line")
    finer = find_soliton(sol.params, sol.h0, dx=max(0.5 * dx, 1.0 / 16.0), x_min=float(sol.x[0]),
                         x_max=float(sol.x[-1]), guess=(sol.x, sol.h, sol.A, sol.V), mass=sol.m,
                         dx_front=0.5 * front, keep_phase=True, band=front_band(sol), scheme=sol.scheme)
    return finer if fixed_mass else resolve(finer, h0=sol.h0)
