"""``soliton``, ``soliton-family``, ``stability`` and ``stability-scan``: thin commands."""
from __future__ import annotations

import os
from dataclasses import fields

from ..config.settings import Parameters
from ..files import write_csv, write_json
from .common import UsageError, log, parse_range, prepare_out

SOLITON_NAMES = ("soliton.json", "profile.csv")
FAMILY_NAMES = ("family.csv", "family.png")
STABILITY_NAMES = ("stability.json", "dispersion.csv", "dispersion.png")
SCAN_NAMES = ("scan.csv", "scan.json", "scan.png")
MAX_Q, MAX_FAMILY = 10_001, 1000  # wavenumbers of a dispersion curve; members of a family or scan


def _parameters(args) -> Parameters:
    return Parameters(**{f.name: getattr(args, f.name) for f in fields(Parameters)})


def _check_soliton_args(args):
    if args.dx is not None and args.dx <= 0:
        raise UsageError(f"--dx must be > 0, got {args.dx}")
    if args.dx_front is not None and not 0 < args.dx_front <= (args.dx or 0.25):
        raise UsageError(f"--dx-front must be in (0, dx], got {args.dx_front}")
    if not 1e-8 <= args.tol < 0.1:
        raise UsageError(f"--tol must be in [1e-8, 0.1), got {args.tol}")
    for name in ("h0", "m"):
        value = getattr(args, name, None)
        if value is not None and value <= 0:
            raise UsageError(f"--{name} must be > 0, got {value}")
    if getattr(args, "branch", None) is not None and getattr(args, "h0", None) is None:
        raise UsageError("--branch chooses between the two members on one deposit: give it with --h0, not --m")
    if args.x_min is not None and args.x_min >= -10:
        raise UsageError(f"--x-min must be well behind the front (< -10), got {args.x_min}")
    _check_line(args.dx or 0.25, -(args.x_min or -120.0) + 30.0, "--dx")
    if args.dx_front is not None:
        _check_line(args.dx_front, 15.0, "--dx-front")


MAX_LINE_NODES = 1_000_000
TRANSLATION_TOL = 1e-6  # |lambda(0)| / max |lambda| that an automatic resolution refines below
MAX_TRANSLATION_REFINEMENTS = 3


def _check_line(dx: float, length: float, flag: str) -> None:
    if length / dx > MAX_LINE_NODES:
        raise UsageError(f"{flag} = {dx:g} gives {length / dx:.3g} nodes on the line; at most {MAX_LINE_NODES}")


def check_arguments(args) -> None:
    """Every check of a soliton or stability command's arguments (used by sweeps too)."""
    _parameters(args)
    _check_soliton_args(args)
    if getattr(args, "q", None) is not None:
        _wavenumbers(args.q)
    if getattr(args, "alpha_range", None) is not None:
        _alphas(args.alpha_range)


def _alphas(text: str):
    import numpy as np

    a, b, n = parse_range(text, "--alpha-range")
    if a <= 0:
        raise UsageError(f"--alpha-range must be positive, got {text!r}")
    if n > MAX_FAMILY:
        raise UsageError(f"--alpha-range asks for {n} values; at most {MAX_FAMILY}")
    return np.linspace(a, b, n)


def _say(message):
    print(f"  {message}", flush=True)


def _reach(args, params):
    """The soliton the arguments ask for, and how it was resolved: with --dx as given, or
    (default) refined until V, m and h_max change by less than --tol (``soliton.resolved``).

    On a deposit (--h0) both members of the family are looked for, and --branch (default: large,
    the one time evolution selects) is taken; at a mass (--m) the member's branch is reported."""
    from ..onedim import branches, soliton
    auto = args.dx is None
    s = soliton.reach(params, h0=args.h0, m=args.m, dx=args.dx or 0.25, x_min=args.x_min, dx_front=args.dx_front,
                      progress=_say)
    which = {}
    if args.h0 is not None:
        members = branches.both_members(s, grow=args.x_min is None, progress=_say)
        choice = args.branch or "large"
        rows = branches.member_rows(members)
        for b in branches.BRANCHES:
            _say(f"{b}-m member: {_member_text(rows[b])}")
        if members[choice] is None:
            raise soliton.SolitonError(f"the {choice}-m member on h0 = {args.h0:g} was not found"
                                       f" ({members['error']}); the {members['first']}-m member was"
                                       f" (m = {s.m:.5g}): ask for it with --branch {members['first']}")
        s = members[choice]
        which = dict(branch=choice, members=rows,
                     branch_chosen="--branch" if args.branch else "default (large: the one a run selects)")
        _say(f"taking the {choice}-m member, m = {s.m:.5g}")
    else:
        b, slope = branches.branch_of(s)
        which = dict(branch=b, dh0_dm=slope)
        _say(f"the soliton of mass {s.m:.5g} is on the {b}-m branch (dh0/dm = {slope:.3g})")
    if not auto:
        return s, dict(resolution="as given (--dx)", dx=args.dx, dx_front=args.dx_front, **which)
    s, rep = soliton.resolved(s, fixed_mass=args.m is not None, tol=args.tol, progress=_say)
    return s, dict(resolution="automatic", **rep, **which)


def _member_text(row) -> str:
    if row is None:
        return "not found"
    lam = row["lambda_mass_mode"]
    return (f"m = {row['m']:.5g}, V = {row['V']:.5g}, mass mode lambda(0) = "
            + ("?" if lam is None else f"{lam:.2e}"))


def _branch_line(how) -> str:
    if "members" in how:
        other = "small" if how["branch"] == "large" else "large"
        return (f"\n  {how['branch']}-m member ({how['branch_chosen']});"
                f" the {other}-m one: {_member_text(how['members'][other])}")
    return f"\n  on the {how['branch']}-m branch (dh0/dm = {how['dh0_dm']:.3g})"


def _spacing(s) -> dict:
    d = s.x[1:] - s.x[:-1]
    return dict(dx_used=float(d.max()), dx_front_used=float(d.min()), nodes=len(s.x), x_min=float(s.x[0]))


def cmd_soliton(args) -> int:
    from ..onedim import soliton

    params = _parameters(args)
    _check_soliton_args(args)
    prepare_out(args.out, False, args.force, SOLITON_NAMES)
    s, how = _reach(args, params)
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, "soliton.json"),
               dict(s.summary(), **how, **_spacing(s), tail=soliton.tail(s), ahead=soliton.ahead(s)))
    write_csv(os.path.join(args.out, "profile.csv"), s.profile_rows(), ("x", "h", "A"))
    print(f"soliton: V = {s.V:.6g}, m = {s.m:.6g}, h0 = {s.h0:.6g}, h_max = {s.h_max:.5g}"
          f" (Newton residual {s.residual:.1e}, {len(s.newton_residuals) - 1} iterations)" + _branch_line(how) + "\n"
          f"  written: {os.path.join(args.out, 'soliton.json')}, profile.csv")
    return 0


def cmd_soliton_family(args) -> int:
    import numpy as np

    from ..onedim import soliton
    from ..viz import plots

    params = _parameters(args)
    a, b, n = parse_range(args.h0_range, "--h0-range")
    if a <= 0:
        raise UsageError(f"--h0-range must be positive thicknesses, got {args.h0_range!r}")
    if args.dx <= 0:
        raise UsageError(f"--dx must be > 0, got {args.dx}")
    _check_line(args.dx, 150.0, "--dx")
    if n > MAX_FAMILY:
        raise UsageError(f"--h0-range asks for {n} members; at most {MAX_FAMILY}")
    prepare_out(args.out, False, args.force, FAMILY_NAMES)
    values = np.linspace(a, b, n)
    start = None
    for h0 in values[np.argsort(np.abs(values - values.mean()))]:  # start near the middle
        try:
            start = soliton.find_soliton(params, float(h0), dx=args.dx)
            break
        except soliton.SolitonError as exc:
            log(f"  h0 = {h0:.4g}: {exc}")
    if start is None:
        raise soliton.SolitonError("no soliton found for any h0 in the range")
    fam = soliton.family(start, values)
    os.makedirs(args.out, exist_ok=True)
    V_m = soliton.velocity_slope(fam)
    write_csv(os.path.join(args.out, "family.csv"),
              [dict(h0=s.h0, m=s.m, V=s.V, h_max=s.h_max, h_minus=s.h_minus, front_width=s.front_width, V_m=v)
               for s, v in zip(fam, V_m)])
    plots.family(fam, os.path.join(args.out, "family.png"))
    missing = [f"{v:.4g}" for v in values if not any(abs(s.h0 - v) < 1e-9 for s in fam)]
    print(f"family: {len(fam)} solitons, h0 in [{fam[0].h0:.4g}, {fam[-1].h0:.4g}],"
          f" m in [{min(s.m for s in fam):.4g}, {max(s.m for s in fam):.4g}]"
          + (f"; none found at h0 = {', '.join(missing)}" if missing else "")
          + f"\n  written: {os.path.join(args.out, 'family.csv')}, family.png")
    return 0


def _wavenumbers(text: str):
    import numpy as np

    a, b, n = parse_range(text, "--q")
    if a < 0:
        raise UsageError(f"--q must be wavenumbers >= 0, got {text!r}")
    if n > MAX_Q:
        raise UsageError(f"--q asks for {n} wavenumbers; at most {MAX_Q}")
    return np.linspace(a, b, n)


def cmd_stability(args) -> int:
    import numpy as np

    from ..onedim import soliton, stability
    from ..viz import plots

    params = _parameters(args)
    _check_soliton_args(args)
    qs = _wavenumbers(args.q)
    prepare_out(args.out, False, args.force, STABILITY_NAMES)
    s, how = _reach(args, params)
    res = stability.analyze(s, qs, progress=_say)
    # The translation eigenvalue is 0 for the exact soliton: its size against the spectrum's is
    # the discretization's own error gauge; an automatic resolution refines until it is small.
    def relative(res):
        return abs(res.goldstone) / max(float(np.abs(res.lam.real).max()), abs(res.goldstone), 1e-300)

    how["translation_check"] = "passed"
    if how["resolution"] != "automatic" and relative(res) > TRANSLATION_TOL:
        how["translation_check"] = f"not refined (explicit spacing): {relative(res):.1e}"
        _say(f"warning: the translation eigenvalue is {relative(res):.1e} of the spectrum's scale at the"
             f" given spacing (> {TRANSLATION_TOL:g}); without --dx the line is refined until it is below")
    for _ in range(MAX_TRANSLATION_REFINEMENTS):
        if how["resolution"] != "automatic" or relative(res) <= TRANSLATION_TOL:
            break
        _say(f"translation eigenvalue {res.goldstone:.1e} is {relative(res):.1e} of the spectrum's scale"
             f" (> {TRANSLATION_TOL:g}): refining")
        finer = soliton.refine_once(s, fixed_mass=args.m is not None)
        again = stability.analyze(finer, qs, progress=_say)
        if relative(again) > 0.5 * relative(res):  # not a discretization error any more
            how["translation_check"] = f"stagnated at {relative(again):.1e}"
            _say(f"warning: the translation eigenvalue does not fall with the spacing ({relative(again):.1e});"
                 " kept the previous level")
            break
        s, res = finer, again
    else:
        if how["resolution"] == "automatic" and relative(res) > TRANSLATION_TOL:
            how["translation_check"] = f"not reached: {relative(res):.1e}"
            _say(f"warning: the translation eigenvalue is still {relative(res):.1e} of the spectrum's scale")
    how["translation_relative"] = relative(res)
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, "stability.json"),
               dict(res.summary(), **how, **_spacing(s), tail=soliton.tail(s), ahead=soliton.ahead(s)))
    write_csv(os.path.join(args.out, "dispersion.csv"), res.rows())
    plots.dispersion(res, os.path.join(args.out, "dispersion.png"))
    r = res.reduced
    print(f"stability of the soliton m = {s.m:.5g}, h0 = {s.h0:.5g}, V = {s.V:.5g}:\n"
          f"  q* = {res.q_star:.5g}, lambda* = {res.lambda_star:.5g};"
          f" translation mode lambda(0) = {res.goldstone:.1e} ({how['translation_relative']:.0e} of max |lambda|)\n"
          f"  reduced theory: zeta1 = {r.zeta1:.4g}, zeta2 = {r.zeta2:.4g}, tau = {r.tau:.4g},"
          f" V_m = {r.V_m:.4g}; 2 V_h zeta1 / V = {r.criterion:.3g}"
          f" ({'unstable' if r.criterion > 1 else 'stable'} by Eq. 14); mass mode lambda(0) = {res.mass_mode:.2e}"
          + _branch_line(how) + "\n"
          f"  written: {os.path.join(args.out, 'stability.json')}, dispersion.csv, dispersion.png")
    return 0


def _scan_line(row):
    if "stopped" in row:
        log(f"  warning: {row['stopped']}")
    else:
        log(f"  alpha = {row['alpha']:.4g}: q* = {row['q_star']:.4g}, lambda* = {row['lambda_star']:.3g}")


def cmd_stability_scan(args) -> int:

    from ..onedim import stability
    from ..viz import plots

    params = _parameters(args)
    _check_soliton_args(args)
    alphas = _alphas(args.alpha_range)
    qs = _wavenumbers(args.q)
    prepare_out(args.out, False, args.force, SCAN_NAMES)
    scan = stability.scan_alpha(params, alphas, args.m, qs,
                                dx=args.dx or 0.25, x_min=args.x_min, dx_front=args.dx_front,
                                progress=_scan_line)
    os.makedirs(args.out, exist_ok=True)
    write_csv(os.path.join(args.out, "scan.csv"), [{k: float(v) for k, v in r.items()} for r in scan["rows"]])
    write_json(os.path.join(args.out, "scan.json"), {k: v for k, v in scan.items() if k != "rows"})
    plots.alpha_scan(scan, os.path.join(args.out, "scan.png"))
    print(f"scan over alpha at m = {args.m:g}: alpha_c = {scan['alpha_c']}"
          " (numerical, where lambda ~ c q^2 changes sign),"
          f" {scan['alpha_c_reduced']} (reduced criterion 2 V_h zeta1 / V = 1)\n"
          f"  written: {os.path.join(args.out, 'scan.csv')}, scan.json, scan.png")
    if scan["stopped"] and scan["alpha_c"] is None:  # the rows are written; the threshold is not found
        raise stability.StabilityError(f"the scan stopped before q* reached 0: {scan['stopped']}")
    return 0


def _parameter_flags(parser, finite):
    """--alpha --delta0 --beta --phi, defaulting to the model's Parameters."""
    for f in fields(Parameters):
        parser.add_argument(f"--{f.name}", type=finite, default=f.default, help=f.metadata["doc"])


def _soliton_flags(parser, finite, which: bool = True):
    """The model parameters, (--h0 | --m), the line mesh, and --out/--force."""
    _parameter_flags(parser, finite)
    if which:
        group = parser.add_mutually_exclusive_group(required=True)
        group.add_argument("--h0", type=finite, help="deposit thickness")
        group.add_argument("--m", type=finite, help="trapped mass (h0 is then found)")
    parser.add_argument("--dx", type=finite, default=None,
                        help="line spacing (default: automatic, refined until V, m and h_max change by < --tol)")
    parser.add_argument("--tol", type=finite, default=1e-3,
                        help="relative tolerance of the automatic resolution (default 1e-3)")
    parser.add_argument("--x-min", type=finite, default=None,
                        help="rear end of the line (front at 0); default: from -120, lengthened until the"
                             " soliton's tail fits (A and h - h0 at the rear below 1e-5 of their peaks)")
    parser.add_argument("--dx-front", type=finite, default=None,
                        help="finer spacing in the band around the front (-10 < x < 5, widened over the"
                             " steep part of h; shock-like solitons)")
    if which:
        parser.add_argument("--branch", choices=("small", "large"), default=None,
                            help="with --h0: which of the two members on that deposit (default: large, the"
                                 " stable one a run selects; small is below the fold of h0(m))")
    parser.add_argument("--out", required=True)
    parser.add_argument("--force", action="store_true", help="replace this command's results in a non-empty DIR")


def register(sub, finite) -> None:
    sol = sub.add_parser("soliton", help="steady travelling soliton (co-moving frame, Newton)")
    _soliton_flags(sol, finite)
    sol.set_defaults(func=cmd_soliton)

    fam = sub.add_parser("soliton-family", help="the soliton family over a range of h0, with a Fig. 1-like plot")
    _parameter_flags(fam, finite)
    fam.add_argument("--h0-range", required=True, metavar="A:B:N")
    fam.add_argument("--dx", type=finite, default=0.25)
    fam.add_argument("--out", required=True)
    fam.add_argument("--force", action="store_true")
    fam.set_defaults(func=cmd_soliton_family)

    stab = sub.add_parser("stability", help="transverse growth rate lambda(q) of a soliton (paper Fig. 2)")
    _soliton_flags(stab, finite)
    stab.add_argument("--q", default="0:0.3:61", metavar="A:B:N", help="wavenumbers (default 0:0.3:61)")
    stab.set_defaults(func=cmd_stability)

    scan = sub.add_parser("stability-scan", help="optimal wavenumber q*(alpha) and alpha_c at fixed m (Fig. 2 inset)")
    _soliton_flags(scan, finite, which=False)
    scan.add_argument("--alpha-range", required=True, metavar="A:B:N")
    scan.add_argument("--m", type=finite, default=102.0, help="trapped mass, held fixed (default 102)")
    scan.add_argument("--q", default="0:0.2:41", metavar="A:B:N")
    scan.set_defaults(func=cmd_stability_scan)
