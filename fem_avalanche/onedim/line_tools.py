"""One call per question about solitons: the same answer from Python, the command line and a sweep.

* ``soliton(params, h0=... | m=...)``: the travelling soliton (Eqs. 7-8) on a deposit h0 or of a
  trapped mass m, by the first route that works (``soliton.reach``). By default the line is refined
  until V, m (h0 at fixed m) and h_max change by less than ``tol`` (``resolution.resolved``); ``dx``
  fixes it instead. On a deposit both members of the family are looked for and ``branch``
  (default ``"large"``, the one a 2D run selects) is taken.
* ``stability(...)``: its transverse growth rate lambda(q), the reduced theory, and, under the
  automatic resolution, refinement until the translation eigenvalue lambda(0), zero for the exact
  soliton, is below ``TRANSLATION_TOL`` of the spectrum's scale.
* ``soliton_family(params, h0s)`` and ``stability_scan(params, alphas, m)``.

Each returns a report whose ``record()`` is the JSON the command writes and ``save(out)`` writes it.
"""
from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..arguments import checked
from ..config.settings import MAX_THICKNESS, Parameters, SchemeSettings
from ..constants import LINE_X_MIN
from ..errors import ArgumentError
from ..files import csv_text, json_text, write_csv, write_texts
from ..progress import report, warn
from . import branches as branches_mod
from . import resolution
from . import soliton as soliton_mod
from . import stability as stability_mod
from .steady import Soliton, SolitonError
from .steady import time_limit as limited

MAX_GIVEN_NODES = soliton_mod.MAX_REFINED_NODES  # the largest line an explicit dx may ask for
MAX_Q, MAX_FAMILY = 10_001, 1000  # wavenumbers of a dispersion curve; members of a family or scan
MAX_LINE_DX = 1.0  # the coarsest line spacing: the front is a few grains wide
MAX_WAVENUMBER = 2 * np.pi  # q of a transverse wave one grain long: the continuum model ends there
TRANSLATION_TOL = 1e-6  # |lambda(0)| / max |lambda| that an automatic resolution refines below
MAX_TRANSLATION_REFINEMENTS = 3
TIME_LIMIT = 600.0  # seconds a soliton search may take: a search where none exists ends
DEFAULT_QS = np.linspace(0.0, 0.3, 61)
DEFAULT_SCAN_QS = np.linspace(0.0, 0.2, 41)
SOLITON_FILES = ("soliton.json", "profile.csv")
FAMILY_FILES = ("family.csv", "family.png")
STABILITY_FILES = ("stability.json", "dispersion.csv", "dispersion.png")
SCAN_FILES = ("scan.csv", "scan.json", "scan.png")


def check_line(h0=None, m=None, dx=None, dx_front=None, tol=1e-3, x_min=None, branch=None,
               time_limit=None) -> None:
    """Every check of a soliton's arguments, before anything is computed."""
    if time_limit is not None and not 0 < time_limit < 1e7:
        raise ArgumentError("{time_limit} must be in (0, 1e7) seconds, got {v}", "time_limit", v=time_limit)
    if dx is not None and not 0 < dx <= MAX_LINE_DX:
        raise ArgumentError("{dx} must be in (0, {k:g}] grains (a coarser line does not resolve the front), got {v}",
                            "dx", k=MAX_LINE_DX, v=dx)
    if dx_front is not None and not 0 < dx_front <= (dx or 0.25):
        raise ArgumentError("{dx_front} must be in (0, {dx}], got {v}", "dx_front", "dx", v=dx_front)
    if not 1e-8 <= tol < 0.1:
        raise ArgumentError("{tol} must be in [1e-8, 0.1), got {v}", "tol", v=tol)
    for name, value in (("h0", h0), ("m", m)):
        if value is not None and not value > 0:
            raise ArgumentError("{" + name + "} must be > 0, got {v}", name, v=value)
    if h0 is not None and h0 > MAX_THICKNESS:
        raise ArgumentError("{h0} must be at most {k:g} grains, got {v:g}", "h0", k=MAX_THICKNESS, v=h0)
    if branch is not None:
        if branch not in branches_mod.BRANCHES:
            raise ArgumentError("{branch} must be 'small' or 'large', got {v!r}", "branch", v=branch)
        if h0 is None:
            raise ArgumentError("{branch} chooses between the two members on one deposit: give it with {h0},"
                                " not {m}", "branch", "h0", "m")
    if x_min is not None and not x_min < -10:
        raise ArgumentError("{x_min} must be well behind the front (< -10), got {v}", "x_min", v=x_min)
    _check_nodes(dx or 0.25, -(x_min or LINE_X_MIN) + 30.0, "dx")
    if dx_front is not None:
        _check_nodes(dx_front, 15.0, "dx_front")


def _check_nodes(dx: float, length: float, name: str) -> None:
    if length / dx > MAX_GIVEN_NODES:
        raise ArgumentError("{" + name + "} = {v:g} gives {n:.3g} nodes on the line; at most {k}", name, v=dx,
                            n=length / dx, k=MAX_GIVEN_NODES)


def check_values(values, name: str, largest: int, low: float = 0.0, strict: bool = False) -> np.ndarray:
    """A list of wavenumbers, thicknesses or alphas: finite, at least one, >= low (> low if strict)."""
    v = np.asarray(values, float).ravel()
    if not 1 <= len(v) <= largest:
        raise ArgumentError("{" + name + "} asks for {n} values; at least 1, at most {k}", name, n=len(v), k=largest)
    if not np.all(np.isfinite(v)) or np.any(v < low) or (strict and np.any(v == low)):
        raise ArgumentError("{" + name + "} must be finite and " + (">" if strict else ">=") + " {low:g}", name,
                            low=low)
    return v


def check_wavenumbers(qs) -> np.ndarray:
    """Transverse wavenumbers: as ``check_values``, and at most ``MAX_WAVENUMBER``."""
    v = check_values(qs, "qs", MAX_Q)
    if v.max() > MAX_WAVENUMBER:
        raise ArgumentError("{qs}: q must be at most {k:.4g} (a wave one grain long), got {v:g}", "qs",
                            k=MAX_WAVENUMBER, v=float(v.max()))
    return v


@dataclass(frozen=True)
class Member:
    """One of the two solitons on a deposit; ``lambda_mass_mode`` > 0: the unstable small-m branch."""
    m: float
    V: float
    h0: float
    h_max: float
    lambda_mass_mode: float | None


@dataclass
class SolitonReport:
    """A soliton and how it was reached: ``resolution`` "automatic" (with the relative error
    estimate of V, m or h0, and h_max) or "as given" (``dx``, ``dx_front``); its ``branch`` of the
    family and, on a deposit, both ``members`` (None where not found).

    Attributes
    ----------
    soliton : Soliton
        The soliton.
    branch : str
        ``"small"`` or ``"large"``: its side of the fold of h0(m).
    resolution : str
        ``"automatic"`` or ``"as given"``.
    tolerance : float or None
        The automatic resolution's tolerance.
    levels : int or None
        Lines the automatic resolution solved on.
    error_estimate, change : dict or None
        The automatic resolution's relative error estimate and last change of V, m (or h0), h_max.
    dx, dx_front : float or None
        The spacing given (``"as given"``).
    dh0_dm : float or None
        The family's slope at this soliton (given m).
    members : dict of str to Member or None
        On a deposit: both members (None where not found).
    member_search : str or None
        Why the other member was not found ("both found" if it was).
    branch_chosen : str or None
        Whether the branch was given or the default.
    """
    soliton: Soliton
    branch: str
    resolution: str
    tolerance: float | None = None
    levels: int | None = None
    error_estimate: dict | None = None
    change: dict | None = None
    dx: float | None = None
    dx_front: float | None = None
    dh0_dm: float | None = None
    members: dict[str, Member | None] | None = None
    member_search: str | None = None
    branch_chosen: str | None = None

    def how(self) -> dict:
        if self.resolution == "automatic":
            out = dict(resolution="automatic", tolerance=self.tolerance, levels=self.levels,
                       error_estimate=self.error_estimate, change=self.change)
        else:
            out = dict(resolution="as given (dx)", dx=self.dx, dx_front=self.dx_front)
        if self.members is None:
            return dict(out, branch=self.branch, dh0_dm=self.dh0_dm)
        rows = {b: None if mem is None else mem.__dict__.copy() for b, mem in self.members.items()}
        return dict(out, branch=self.branch, members=dict(rows, search=self.member_search),
                    branch_chosen=self.branch_chosen)

    def record(self) -> dict:
        """soliton.json: the soliton's numbers, how it was reached, its line."""
        return dict(self.soliton.summary(), **self.how(), **line_of(self.soliton))

    def save(self, out: str) -> None:
        os.makedirs(out, exist_ok=True)
        write_texts({os.path.join(out, "soliton.json"): json_text(self.record()),  # both or neither
                     os.path.join(out, "profile.csv"): csv_text(self.soliton.profile_rows(), ("x", "h", "A"))})


def line_of(s: Soliton) -> dict:
    d = s.x[1:] - s.x[:-1]
    return dict(dx_used=float(d.max()), dx_front_used=float(d.min()), nodes=len(s.x), x_min=float(s.x[0]),
                tail=soliton_mod.tail(s), ahead=soliton_mod.ahead(s), scheme=asdict(s.scheme))


def member_of(s: Soliton | None) -> Member | None:
    if s is None:
        return None
    _, mass, _ = stability_mod.zero_modes(stability_mod.TransverseStability(s), s)
    return Member(m=s.m, V=s.V, h0=s.h0, h_max=s.h_max,
                  lambda_mass_mode=None if mass is None else float(mass.lam.real))


@checked
def soliton(params: Parameters | None = None, *, h0: float | None = None, m: float | None = None,
            dx: float | None = None, tol: float = 1e-3, x_min: float | None = None, dx_front: float | None = None,
            branch: str | None = None, scheme: SchemeSettings | None = None,
            time_limit: float | None = TIME_LIMIT) -> SolitonReport:
    """The travelling soliton at ``params`` on deposit ``h0`` or of trapped mass ``m``.

    Parameters
    ----------
    params : the model's parameters (default: the Fig. 3 ones).
    h0, m : exactly one: the deposit, or the trapped mass (h0 is then found).
    dx : line spacing; default: automatic, refined until V, m (or h0) and h_max change by < tol.
    tol : the automatic resolution's relative tolerance.
    x_min : the line's rear end (front at 0); default: from -120, lengthened until the tail fits.
    dx_front : a finer spacing in the band around the front.
    branch : with h0: "small" or "large" (default), the member below or above the fold of h0(m).
    scheme : the discretization's rules (``SchemeSettings``: mass matrix of the h-equation, quadrature
        of the reaction and of the mobility), as in the 2D solver; default: the lumped scheme
        (``SchemeSettings.lumped()``: the line is refined until converged, whatever its rules).
    time_limit : seconds the search may take (None: no limit); then SolitonError: where no
        soliton exists the routes can search for a long time.

    Returns
    -------
    SolitonReport
    """
    params = params or Parameters()
    if (h0 is None) == (m is None):
        raise ArgumentError("give exactly one of {h0} and {m}", "h0", "m")
    check_line(h0, m, dx, dx_front, tol, x_min, branch, time_limit)
    with limited(time_limit):
        s = soliton_mod.reach(params, h0=h0, m=m, dx=dx or 0.25, x_min=x_min, dx_front=dx_front, scheme=scheme)
        found = branches_mod.both_members(s, grow=x_min is None) if h0 is not None else None
    extra: dict[str, Any] = {}
    if found is not None:
        members = {b: member_of(found.of(b)) for b in branches_mod.BRANCHES}
        for b in branches_mod.BRANCHES:
            report("soliton", f"{b}-m member: {member_text(members[b])}")
        choice = branch or "large"
        chosen = found.of(choice)
        if chosen is None:
            raise SolitonError(f"the {choice}-m member on h0 = {h0:g} was not found ({found.error}); the"
                               f" {found.first}-m member was (m = {s.m:.5g}): ask for branch = {found.first!r}")
        s = chosen
        extra = dict(branch=choice, members=members, member_search=found.error or "both found",
                     branch_chosen="given" if branch else "default (large: the one a run selects)")
        report("soliton", f"taking the {choice}-m member, m = {s.m:.5g}")
    else:
        b, slope = branches_mod.branch_of(s)
        extra = dict(branch=b, dh0_dm=slope)
        report("soliton", f"the soliton of mass {s.m:.5g} is on the {b}-m branch (dh0/dm = {slope:.3g})")
    if dx is not None:
        return SolitonReport(s, resolution="as given", dx=dx, dx_front=dx_front, **extra)
    s, rep = resolution.resolved(s, fixed_mass=m is not None, tol=tol)
    return SolitonReport(s, resolution="automatic", **rep, **extra)


def member_text(row: Member | None) -> str:
    if row is None:
        return "not found"
    lam = row.lambda_mass_mode
    return f"m = {row.m:.5g}, V = {row.V:.5g}, mass mode lambda(0) = " + ("?" if lam is None else f"{lam:.2e}")


@dataclass
class StabilityReport:
    """lambda(q) of a soliton (``result``), the soliton's report, and the check of the translation
    eigenvalue: ``translation_relative`` = |lambda(0)| / max |lambda|, and what the check found.

    Attributes
    ----------
    result : StabilityResult
        lambda(q) and what is derived from it.
    soliton : SolitonReport
        The soliton's report.
    translation_check : str
        What the check of the translation eigenvalue found.
    translation_relative : float
        |lambda(0)| / max |lambda| (0 for the exact soliton).
    """
    result: stability_mod.StabilityResult
    soliton: SolitonReport
    translation_check: str
    translation_relative: float

    def record(self) -> dict:
        return dict(self.result.summary(), **self.soliton.how(), translation_check=self.translation_check,
                    translation_relative=self.translation_relative, **line_of(self.soliton.soliton))

    def save(self, out: str) -> None:
        """stability.json and dispersion.csv (the picture: ``viz.plots.dispersion``)."""
        os.makedirs(out, exist_ok=True)
        write_texts({os.path.join(out, "stability.json"): json_text(self.record()),  # both or neither
                     os.path.join(out, "dispersion.csv"): csv_text(self.result.rows())})


def _relative(res) -> float:
    return abs(res.goldstone) / max(float(np.abs(res.lam.real).max()), abs(res.goldstone), 1e-300)


@checked
def stability(params: Parameters | None = None, *, h0: float | None = None, m: float | None = None,
              qs=DEFAULT_QS, dx: float | None = None, tol: float = 1e-3, x_min: float | None = None,
              dx_front: float | None = None, branch: str | None = None,
              scheme: SchemeSettings | None = None, time_limit: float | None = TIME_LIMIT) -> StabilityReport:
    """The transverse growth rate lambda(q) of the soliton ``soliton(...)`` gives, on wavenumbers qs.

    The translation eigenvalue is 0 for the exact soliton: its size against the spectrum's is the
    discretization's own error gauge. Under the automatic resolution (no ``dx``) the line is refined
    until it is below ``TRANSLATION_TOL``; with ``dx`` given, a larger one is reported (a warning).
    The arguments are ``soliton``'s; ``scheme`` also sets the A-equation's mass matrix of lambda B u = L u.

    Parameters
    ----------
    params, h0, m, dx, tol, x_min, dx_front, branch, time_limit
        As in ``soliton``: the soliton whose stability is computed.
    qs : array_like
        The wavenumbers q (at most ``MAX_Q``, each >= 0).
    scheme : SchemeSettings, optional
        The line's rules, for the soliton and for lambda B u = L u.

    Returns
    -------
    StabilityReport
    """
    qs = check_wavenumbers(qs)
    check_line(h0, m, dx, dx_front, tol, x_min, branch)
    sol = soliton(params, h0=h0, m=m, dx=dx, tol=tol, x_min=x_min, dx_front=dx_front, branch=branch, scheme=scheme,
                  time_limit=time_limit)
    s, res = sol.soliton, stability_mod.analyze(sol.soliton, qs)
    check = "passed"
    if sol.resolution != "automatic":
        if _relative(res) > TRANSLATION_TOL:
            check = f"not refined (explicit spacing): {_relative(res):.1e}"
            warn("stability", f"the translation eigenvalue is {_relative(res):.1e} of the spectrum's"
                                f" scale at the given spacing (> {TRANSLATION_TOL:g}); without dx the line is"
                                " refined until it is below")
        return StabilityReport(res, sol, check, _relative(res))
    for _ in range(MAX_TRANSLATION_REFINEMENTS):
        if _relative(res) <= TRANSLATION_TOL:
            break
        report("stability", f"translation eigenvalue {res.goldstone:.1e} is {_relative(res):.1e} of the"
                            f" spectrum's scale (> {TRANSLATION_TOL:g}): refining")
        finer = soliton_mod.refine_once(s, fixed_mass=m is not None)
        again = stability_mod.analyze(finer, qs)
        if _relative(again) > 0.5 * _relative(res):  # not a discretization error any more
            check = f"stagnated at {_relative(again):.1e}"
            warn("stability", f"the translation eigenvalue does not fall with the spacing"
                                f" ({_relative(again):.1e}); kept the previous level")
            break
        s, res = finer, again
    else:
        if _relative(res) > TRANSLATION_TOL:
            check = f"not reached: {_relative(res):.1e}"
            warn("stability", f"the translation eigenvalue is still {_relative(res):.1e} of the"
                                " spectrum's scale")
    sol.soliton = s
    return StabilityReport(res, sol, check, _relative(res))


@dataclass
class FamilyReport:
    """Solitons over a range of deposits h0, each with V_m = dV/dm along the family; ``missing``:
    the h0 asked for where none was found.

    Attributes
    ----------
    solitons : list of Soliton
        The family, sorted by h0.
    V_m : ndarray
        dV/dm at each member.
    missing : list of float
        The h0 (or m) asked for where none was found.
    """
    solitons: list[Soliton]
    V_m: np.ndarray
    missing: list[float] = field(default_factory=list)

    def rows(self) -> list[dict]:
        return [dict(h0=s.h0, m=s.m, V=s.V, h_max=s.h_max, h_minus=s.h_minus, front_width=s.front_width, V_m=v)
                for s, v in zip(self.solitons, self.V_m)]

    def save(self, out: str) -> None:
        """family.csv (the picture: ``viz.plots.family``)."""
        os.makedirs(out, exist_ok=True)
        write_csv(os.path.join(out, "family.csv"), self.rows())


@checked
def soliton_family(params: Parameters | None = None, *, h0s=None, ms=None, dx: float = 0.25,
                   scheme: SchemeSettings | None = None, time_limit: float | None = TIME_LIMIT) -> FamilyReport:
    """The soliton family on the deposits ``h0s`` (continued in h0 from the one found nearest their
    middle), or of the trapped masses ``ms`` (continued in m, both ways from the middle one; the
    line is lengthened as the tails grow).

    Parameters
    ----------
    params : the model's parameters (default: the Fig. 3 ones).
    h0s, ms : exactly one: the deposits, or the trapped masses (at most MAX_FAMILY, each > 0).
    dx : the line spacing, the same for every member.
    scheme : the discretization's rules, as in ``soliton``.
    time_limit : seconds the whole family may take (None: no limit); then SolitonError.

    Returns
    -------
    FamilyReport : the solitons found (``missing``: the h0 or m where none was), with dV/dm.
    """
    params = params or Parameters()
    if (h0s is None) == (ms is None):
        raise ArgumentError("give exactly one of {h0s} and {ms}", "h0s", "ms")
    check_line(dx=dx, time_limit=time_limit)
    _check_nodes(dx, 150.0, "dx")
    with limited(time_limit):
        return _family(params, h0s, ms, dx, scheme)


def _family(params: Parameters, h0s, ms, dx: float, scheme) -> FamilyReport:
    if ms is not None:
        return _mass_family(params, check_values(ms, "ms", MAX_FAMILY, strict=True), dx, scheme)
    values = check_values(h0s, "h0s", MAX_FAMILY, strict=True)
    start = None
    for h0 in values[np.argsort(np.abs(values - values.mean()))]:  # start near the middle
        try:
            start = soliton_mod.find_soliton(params, float(h0), dx=dx, scheme=scheme)
            break
        except SolitonError as exc:
            report("soliton", f"h0 = {h0:.4g}: {exc}")
    if start is None:
        raise SolitonError("no soliton found for any h0 in the range")
    fam = soliton_mod.family(start, values)
    missing = [float(v) for v in values if not any(abs(s.h0 - v) < 1e-9 for s in fam)]
    return FamilyReport(fam, soliton_mod.velocity_slope(fam), missing)


def _mass_family(params: Parameters, ms: np.ndarray, dx: float, scheme) -> FamilyReport:
    """Solitons of the masses ``ms``: the middle one reached (``soliton.reach``), then each
    continued in m from its neighbour towards both ends; a branch stops where continuation fails."""
    ms = np.unique(ms)
    mid = len(ms) // 2
    start = soliton_mod.reach(params, m=float(ms[mid]), dx=dx, x_min=None, scheme=scheme)
    fam = [start]
    for side in (ms[mid + 1:], ms[:mid][::-1]):
        s = start
        for m in side:
            try:
                s = soliton_mod.soliton_with_mass(params, float(m), start=s, grow=True)
            except SolitonError as exc:
                report("soliton", f"m = {m:.5g}: {exc}; the family ends there")
                break
            fam.append(s)
    fam.sort(key=lambda s: s.m)
    missing = [float(v) for v in ms if not any(abs(s.m - v) < 1e-6 * v for s in fam)]
    return FamilyReport(fam, soliton_mod.velocity_slope(fam), missing)


@checked
def stability_scan(params: Parameters | None = None, *, alphas, m: float = 102.0, qs=DEFAULT_SCAN_QS,
                   dx: float | None = None, x_min: float | None = None,
                   dx_front: float | None = None, scheme: SchemeSettings | None = None,
                   time_limit: float | None = TIME_LIMIT) -> stability_mod.AlphaScan:
    """q*(alpha) and lambda*(alpha) at fixed trapped mass m, and alpha_c (``stability.scan_alpha``).

    Parameters
    ----------
    params : the other parameters (delta0, beta, phi; default: the Fig. 3 ones).
    alphas : the alphas, continued from the largest down (at most MAX_FAMILY, each > 0).
    m : the trapped mass, held fixed.
    qs : the wavenumbers of each lambda(q).
    dx, x_min, dx_front : the line, as in ``soliton`` (dx default 0.25).
    scheme : the discretization's rules, as in ``stability``.
    time_limit : seconds the first soliton's search may take, as in ``soliton``.

    Returns
    -------
    AlphaScan : a row per alpha reached, alpha_c (numerical and reduced), why it stopped early.
    """
    params = params or Parameters()
    alphas = check_values(alphas, "alphas", MAX_FAMILY, strict=True)
    qs = check_wavenumbers(qs)
    check_line(m=m, dx=dx, dx_front=dx_front, x_min=x_min, time_limit=time_limit)
    return stability_mod.scan_alpha(params, alphas, m, qs, dx=dx or 0.25, x_min=x_min, dx_front=dx_front,
                                    scheme=scheme, time_limit=time_limit)
