"""``soliton``, ``soliton-family``, ``stability`` and ``stability-scan``: thin commands."""
from __future__ import annotations

import os
from dataclasses import fields

from ..config.ranges import parse_range
from ..config.settings import Parameters
from ..files import prepare_out, writing
from ..onedim import line_tools
from ..onedim.stability import StabilityError
from ..onedim.steady import LINE_SCHEME
from ..viz import plots
from .common import scheme_flags, scheme_of


def _parameters(args) -> Parameters:
    return Parameters(**{f.name: getattr(args, f.name) for f in fields(Parameters)})


def _line(args) -> dict:
    """The line's arguments of ``line_tools.soliton`` from the flags."""
    return dict(dx=args.dx, tol=args.tol, x_min=args.x_min, dx_front=args.dx_front, time_limit=args.time_limit)


def _branch_line(rep: line_tools.SolitonReport) -> str:
    if rep.members is not None:
        other = "small" if rep.branch == "large" else "large"
        chosen = "--branch" if rep.branch_chosen == "given" else rep.branch_chosen
        return (f"\n  {rep.branch}-m member ({chosen});"
                f" the {other}-m one: {line_tools.member_text(rep.members[other])}")
    return f"\n  on the {rep.branch}-m branch (dh0/dm = {rep.dh0_dm:.3g})"


def cmd_soliton(args) -> int:
    params = _parameters(args)
    line_tools.check_line(args.h0, args.m, args.dx, args.dx_front, args.tol, args.x_min, args.branch, args.time_limit)
    prepare_out(args.out, False, args.force, line_tools.SOLITON_FILES, remove=False)
    with writing(args.out):
        rep = line_tools.soliton(params, h0=args.h0, m=args.m, branch=args.branch,
                                 scheme=scheme_of(args, LINE_SCHEME), **_line(args))
        rep.save(args.out)
    s = rep.soliton
    print(f"soliton: V = {s.V:.6g}, m = {s.m:.6g}, h0 = {s.h0:.6g}, h_max = {s.h_max:.5g}"
          f" (Newton residual {s.residual:.1e}, {len(s.newton_residuals) - 1} iterations)" + _branch_line(rep) + "\n"
          f"  written: {os.path.join(args.out, 'soliton.json')}, profile.csv")
    return 0


def cmd_soliton_family(args) -> int:
    params = _parameters(args)
    name, text = ("ms", args.m_range) if args.m_range else ("h0s", args.h0_range)
    most = line_tools.MAX_FAMILY
    values = line_tools.check_values(parse_range(text, name, most), name, most, strict=True)
    line_tools.check_line(dx=args.dx, time_limit=args.time_limit)
    prepare_out(args.out, False, args.force, line_tools.FAMILY_FILES, remove=False)
    with writing(args.out):
        rep = line_tools.soliton_family(params, **{name: values}, dx=args.dx, scheme=scheme_of(args, LINE_SCHEME),
                                        time_limit=args.time_limit)
        rep.save(args.out)
        plots.family(rep.solitons, os.path.join(args.out, "family.png"))
    fam = rep.solitons
    by = "m" if name == "ms" else "h0"
    print(f"family: {len(fam)} solitons, h0 in [{min(s.h0 for s in fam):.4g}, {max(s.h0 for s in fam):.4g}],"
          f" m in [{min(s.m for s in fam):.4g}, {max(s.m for s in fam):.4g}]"
          + (f"; none found at {by} = {', '.join(f'{v:.4g}' for v in rep.missing)}" if rep.missing else "")
          + f"\n  written: {os.path.join(args.out, 'family.csv')}, family.png")
    return 0


def cmd_stability(args) -> int:
    params = _parameters(args)
    qs = line_tools.check_wavenumbers(parse_range(args.q, "qs", line_tools.MAX_Q))
    line_tools.check_line(args.h0, args.m, args.dx, args.dx_front, args.tol, args.x_min, args.branch, args.time_limit)
    prepare_out(args.out, False, args.force, line_tools.STABILITY_FILES, remove=False)
    with writing(args.out):
        rep = line_tools.stability(params, h0=args.h0, m=args.m, qs=qs, branch=args.branch,
                                   scheme=scheme_of(args, LINE_SCHEME), **_line(args))
        rep.save(args.out)
        res, s = rep.result, rep.soliton.soliton
        plots.dispersion(res, os.path.join(args.out, "dispersion.png"))
    r = res.reduced
    print(f"stability of the soliton m = {s.m:.5g}, h0 = {s.h0:.5g}, V = {s.V:.5g}:\n"
          f"  q* = {res.q_star:.5g}, lambda* = {res.lambda_star:.5g};"
          f" translation mode lambda(0) = {res.goldstone:.1e} ({rep.translation_relative:.0e} of max |lambda|)\n"
          f"  reduced theory: zeta1 = {r.zeta1:.4g}, zeta2 = {r.zeta2:.4g}, tau = {r.tau:.4g},"
          f" V_m = {r.V_m:.4g}; 2 V_h zeta1 / V = {r.criterion:.3g}"
          f" ({'unstable' if r.criterion > 1 else 'stable'} by Eq. 14); mass mode lambda(0) = {res.mass_mode:.2e}"
          + _branch_line(rep.soliton) + "\n"
          f"  written: {os.path.join(args.out, 'stability.json')}, dispersion.csv, dispersion.png")
    return 0


def cmd_stability_scan(args) -> int:
    params = _parameters(args)
    alphas = parse_range(args.alpha_range, "alphas", line_tools.MAX_FAMILY)
    alphas = line_tools.check_values(alphas, "alphas", line_tools.MAX_FAMILY, strict=True)
    qs = line_tools.check_wavenumbers(parse_range(args.q, "qs", line_tools.MAX_Q))
    line_tools.check_line(m=args.m, dx=args.dx, dx_front=args.dx_front, tol=args.tol, x_min=args.x_min,
                     time_limit=args.time_limit)
    prepare_out(args.out, False, args.force, line_tools.SCAN_FILES, remove=False)
    with writing(args.out):
        scan = line_tools.stability_scan(params, alphas=alphas, m=args.m, qs=qs, dx=args.dx, x_min=args.x_min,
                                         dx_front=args.dx_front, scheme=scheme_of(args, LINE_SCHEME),
                                         time_limit=args.time_limit)
        scan.save(args.out)
        plots.alpha_scan(scan, os.path.join(args.out, "scan.png"))
    found = lambda a: "not in the scanned range" if a is None else f"{a:.4g}"  # noqa: E731
    print(f"scan over alpha at m = {args.m:g}: alpha_c = {found(scan.alpha_c)}"
          " (numerical, where lambda ~ c q^2 changes sign),"
          f" {found(scan.alpha_c_reduced)} (reduced criterion 2 V_h zeta1 / V = 1)\n"
          f"  written: {os.path.join(args.out, 'scan.csv')}, scan.json, scan.png")
    if scan.stopped and scan.alpha_c is None:  # the rows are written; the threshold is not found
        raise StabilityError(f"the scan stopped before q* reached 0: {scan.stopped}")
    return 0


def _parameter_flags(parser, finite):
    """--alpha --delta0 --beta --phi, defaulting to the model's Parameters."""
    for f in fields(Parameters):
        parser.add_argument(f"--{f.name}", type=finite, default=f.default, help=f.metadata["doc"])


def _soliton_flags(parser, finite, which: bool = True, stability: bool = False):
    """The model parameters, (--h0 | --m), the line mesh, the scheme's rules, and --out/--force."""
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
    parser.add_argument("--time-limit", type=finite, default=line_tools.TIME_LIMIT,
                        help=f"seconds the soliton's search may take (default {line_tools.TIME_LIMIT:g}): where none"
                             " exists the search ends with exit 1")
    scheme_flags(parser, equations=("h", "A") if stability else ("h",), defaults=LINE_SCHEME)
    parser.add_argument("--out", required=True)
    parser.add_argument("--force", action="store_true", help="replace this command's results in a non-empty DIR")


def register(sub, finite) -> None:
    sol = sub.add_parser("soliton", help="steady travelling soliton (co-moving frame, Newton)")
    _soliton_flags(sol, finite)
    sol.set_defaults(func=cmd_soliton)

    fam = sub.add_parser("soliton-family", help="the soliton family over a range of h0, with a Fig. 1-like plot")
    _parameter_flags(fam, finite)
    which = fam.add_mutually_exclusive_group(required=True)
    which.add_argument("--h0-range", metavar="A:B:N", help="deposits h0 (continued in h0)")
    which.add_argument("--m-range", metavar="A:B:N", help="trapped masses m (continued in m, h0 found)")
    fam.add_argument("--dx", type=finite, default=0.25)
    fam.add_argument("--time-limit", type=finite, default=line_tools.TIME_LIMIT,
                     help=f"seconds the family may take (default {line_tools.TIME_LIMIT:g}); then exit 1")
    scheme_flags(fam, equations=("h",), defaults=LINE_SCHEME)
    fam.add_argument("--out", required=True)
    fam.add_argument("--force", action="store_true")
    fam.set_defaults(func=cmd_soliton_family)

    stab = sub.add_parser("stability", help="transverse growth rate lambda(q) of a soliton (paper Fig. 2)")
    _soliton_flags(stab, finite, stability=True)
    stab.add_argument("--q", default="0:0.3:61", metavar="A:B:N", help="wavenumbers (default 0:0.3:61)")
    stab.set_defaults(func=cmd_stability)

    scan = sub.add_parser("stability-scan", help="optimal wavenumber q*(alpha) and alpha_c at fixed m (Fig. 2 inset)")
    _soliton_flags(scan, finite, which=False, stability=True)
    scan.add_argument("--alpha-range", required=True, metavar="A:B:N")
    scan.add_argument("--m", type=finite, default=102.0, help="trapped mass, held fixed (default 102)")
    scan.add_argument("--q", default="0:0.2:41", metavar="A:B:N")
    scan.set_defaults(func=cmd_stability_scan)
