"""The two members of the soliton family on one deposit h0.

The family is parametrized by the trapped mass m; its deposit h0(m) has a minimum (a fold), so
every h0 above it carries two solitons: the small-m member (dh0/dm < 0), which the paper expects
to be unstable and no time evolution reaches, and the large-m member (dh0/dm > 0), the one a long
run selects. ``other_member`` walks along the family in m, through the fold, until h0(m) returns
to the same deposit, and then solves there at fixed h0.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..progress import report
from .arclength import path
from .soliton import lengthened
from .steady import Soliton, SolitonError, resolve

BRANCHES = ("small", "large")
SLOPE_STEP = 1e-2  # relative mass step of the finite difference dh0/dm
MAX_MASS = 2000.0  # the largest m the walk to the large-m member goes to
MIN_MASS = 1.0  # the smallest m the walk to the small-m member goes down to


def slope(sol: Soliton) -> float:
    """dh0/dm at ``sol``: one Newton solve at the mass m (1 + SLOPE_STEP), h0 free."""
    dm = SLOPE_STEP * sol.m
    try:
        other = resolve(sol, mass=sol.m + dm)
    except SolitonError:
        other = resolve(sol, mass=sol.m - dm)
        dm = -dm
    return (other.h0 - sol.h0) / dm


def branch_of(sol: Soliton) -> tuple[str, float]:
    """("small" or "large", dh0/dm): the member's side of the fold of h0(m).

    Parameters
    ----------
    sol : Soliton

    Returns
    -------
    (str, float)
    """
    s = slope(sol)
    return ("large" if s > 0 else "small"), s


def other_member(sol: Soliton, grow: bool = True) -> Soliton:
    """The member on the other side of the fold with the same deposit h0 as ``sol``.

    Pseudo-arclength continuation (``arclength.path``) away from ``sol``'s branch: up in m
    from the small-m member, down from the large-m one. h0 first moves away from the deposit,
    passes the fold, and comes back; once it has crossed sol.h0 again, Newton at fixed h0 from
    the nearer of the two bracketing solitons. ``grow``: lengthen the line when the tail reaches its rear end."""
    target = sol.h0
    branch, s0 = branch_of(sol)
    up = branch == "small"
    report("soliton", f"the soliton m = {sol.m:.5g} is on the {branch}-m branch (dh0/dm = {s0:.3g});"
        f" walking {'up' if up else 'down'} in m to the other member on h0 = {target:.5g}")
    prev, passed_fold, cur, stop = sol, False, None, ""
    try:
        for cur in path(sol, up, grow=grow, lengthen=lengthened):
            if not MIN_MASS <= cur.m <= MAX_MASS or (cur.m > prev.m) != up:
                cur = None
                break
            # On either walk h0 first falls (towards the fold) and then rises again
            passed_fold = passed_fold or cur.h0 > prev.h0
            if passed_fold and cur.h0 >= target:
                break
            report("soliton", f"m = {cur.m:.5g}: h0 = {cur.h0:.5g}, V = {cur.V:.5g}")
            prev, cur = cur, None
    except SolitonError as exc:
        cur, stop = None, f" ({exc})"
    if cur is None:
        raise SolitonError(f"no second member on h0 = {target:.5g}: the walk {'up' if up else 'down'} in m stopped at"
                           f" m = {prev.m:.4g} (h0 = {prev.h0:.4g})"
                           + ("" if up else "; the family may end before the small-m member")
                           + (" after passing the fold" if passed_fold else " before h0 turned back") + stop)
    near = cur if abs(cur.h0 - target) < abs(prev.h0 - target) else prev
    report("soliton", f"h0 = {target:.5g} crossed between m = {prev.m:.5g} and {cur.m:.5g}: solving at fixed h0")
    found = resolve(near, h0=target)
    if grow and found is not (longer := lengthened(found)):
        found = resolve(longer, h0=target)  # lengthening keeps the mass: back to this h0
    if (found.m > sol.m) != up or abs(found.m - sol.m) < 1e-3 * sol.m:
        raise SolitonError(f"the solve at h0 = {target:.5g} returned to the same member (m = {found.m:.5g})")
    return found


@dataclass
class Members:
    """The two solitons on one deposit: ``small`` and ``large`` (None where not found); ``first``:
    the branch of the one the search started from; ``error``: why the other was not found.

    Attributes
    ----------
    small, large : Soliton or None
        The members, None where not found.
    first : str
        The branch the search started from.
    error : str or None
        Why the other member was not found.
    """
    small: Soliton | None
    large: Soliton | None
    first: str
    error: str | None = None

    def of(self, branch: str) -> Soliton | None:
        return self.small if branch == "small" else self.large


def both_members(sol: Soliton, grow: bool = True) -> Members:
    """``sol`` and, if it is found, the other member on the same deposit.

    Parameters
    ----------
    sol : Soliton
        A soliton on its deposit.
    grow : bool
        Lengthen the line as the other member's tail needs.

    Returns
    -------
    Members
    """
    first, _ = branch_of(sol)
    out = Members(small=sol if first == "small" else None, large=sol if first == "large" else None, first=first)
    try:
        other = other_member(sol, grow=grow)
    except SolitonError as exc:
        out.error = str(exc)
    else:
        if first == "small":
            out.large = other
        else:
            out.small = other
    return out
