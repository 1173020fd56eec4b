"""Command line: ``fem-avalanche run CONFIG.toml --out DIR [--set section.key=value ...]``.

Exit codes: 0 success, 2 bad input (config, mesh, output directory), 1 a run that stopped
(its last state saved; continue with --restart).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from . import config as config_mod
from .mesh import MeshError

OUTPUT_NAMES = ("fields.pvd", "diagnostics.csv", "config.toml", "checkpoint.npz", "front.npz",
                # what analyze/render derived from the old run would be stale
                "front_frames.csv", "front_frames.npz", "front.png", "h.gif")


class UsageError(Exception):
    pass


class Progress:
    """One status line on stderr: simulated time, dt, Newton and Krylov iterations."""

    def __init__(self, stream=sys.stderr):
        self.stream, self.tty = stream, stream.isatty()
        self.last = 0.0

    def __call__(self, row: dict, t_end: float):
        now = time.perf_counter()
        if now - self.last < (0.2 if self.tty else 10.0) and row["t"] < t_end:
            return
        self.last = now
        frac = min(1.0, row["t"] / t_end)
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        line = (f"[{bar}] t={row['t']:.4g}/{t_end:g} dt={row['dt']:.2e} step={row['step']}"
                f" newton={row['newton_iterations']} krylov={row['krylov_iterations']}"
                f" mass_drift={row['mass_drift']:+.1e}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")


def _prepare_out(out: str, restart: bool, force: bool, names=OUTPUT_NAMES):
    if restart:
        if not os.path.exists(os.path.join(out, "checkpoint.npz")):
            raise UsageError(f"--restart: no checkpoint.npz in {out}")
        return
    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"--out {out} exists and is not a directory")
    if os.path.isdir(out) and os.listdir(out):
        if not force:
            raise UsageError(f"output directory {out} is not empty; use --force to replace its results"
                             " or --restart to continue the run")
        for name in os.listdir(out):  # only what a run writes; anything else stays
            frame = (name.startswith("fields_") and name.endswith(".vtu")
                     or name.startswith("h_t") and name.endswith(".png"))
            if name in names or (names is OUTPUT_NAMES and frame):
                os.unlink(os.path.join(out, name))


def cmd_run(args) -> int:
    from .simulation import RunError, Simulation

    cfg = config_mod.load(args.config, args.set)
    _prepare_out(args.out, args.restart, args.force)
    if args.restart:
        saved = config_mod.load(os.path.join(args.out, "config.toml"))
        diff = saved.restart_differences(cfg)
        if diff:
            raise UsageError("--restart with a config that changes the run: " + "; ".join(diff))
    sim = Simulation(cfg)
    print(f"mesh: {sim.domain.describe()}", file=sys.stderr)
    progress = Progress()
    try:
        s = sim.run(args.out, restart=args.restart, progress=progress)
    except RunError as exc:
        progress.close()
        print(f"error: {exc}", file=sys.stderr)
        return 1
    progress.close()
    print(f"done: t = {s['t']:g} in {s['steps']} steps ({s['rejected']} rejected), {s['wall_seconds']:.1f} s wall\n"
          f"  mass drift {s['mass_drift']:+.2e}; h in [{s['h_min']:.4g}, {s['h_max']:.4g}]; A_max {s['A_max']:.4g}"
          f" (min before clipping {s['A_min_raw']:.1e})\n"
          f"  front speed {s['front_speed']:.4g}; Newton {s['newton_per_step']:.2f}/step,"
          f" Krylov {s['krylov_per_step']:.1f}/step\n"
          f"  output: {os.path.join(args.out, 'fields.pvd')} (open in ParaView), diagnostics.csv")
    return 0


def cmd_soliton(args) -> int:
    import json

    import numpy as np

    from . import soliton
    from .output import atomic_text

    params = _parameters(args)
    _check_soliton_args(args)
    _prepare_out(args.out, False, args.force, names=("soliton.json", "profile.csv"))
    try:
        s = soliton.reach(params, h0=args.h0, m=args.m, dx=args.dx, x_min=args.x_min, dx_front=args.dx_front)
    except soliton.SolitonError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    os.makedirs(args.out, exist_ok=True)
    info = dict(V=s.V, m=s.m, h0=s.h0, h_max=s.h_max, h_minus=s.h_minus, front_width=s.front_width,
                alpha=params.alpha,
                delta0=params.delta0, beta=params.beta, phi=params.phi, dx=args.dx, dx_front=args.dx_front,
                residual=s.residual,
                newton_residuals=s.newton_residuals)
    atomic_text(os.path.join(args.out, "soliton.json"), json.dumps(info, indent=2) + "\n")
    rows = "\n".join(f"{x!r},{h!r},{a!r}" for x, h, a in zip(s.x.tolist(), s.h.tolist(), s.A.tolist()))
    atomic_text(os.path.join(args.out, "profile.csv"), "x,h,A\n" + rows + "\n")
    print(f"soliton: V = {s.V:.6g}, m = {s.m:.6g}, h0 = {s.h0:.6g}, h_max = {s.h_max:.5g}"
          f" (Newton residual {s.residual:.1e}, {len(s.newton_residuals) - 1} iterations)\n"
          f"  written: {os.path.join(args.out, 'soliton.json')}, profile.csv")
    return 0


def _check_soliton_args(args):
    if args.dx <= 0:
        raise UsageError(f"--dx must be > 0, got {args.dx}")
    if args.dx_front is not None and not 0 < args.dx_front <= args.dx:
        raise UsageError(f"--dx-front must be in (0, dx], got {args.dx_front}")
    for name in ("h0", "m"):
        value = getattr(args, name, None)
        if value is not None and value <= 0:
            raise UsageError(f"--{name} must be > 0, got {value}")
    if args.x_min >= -10:
        raise UsageError(f"--x-min must be well behind the front (< -10), got {args.x_min}")


def _range(text: str):
    try:
        a, b, n = text.split(":")
        a, b, n = float(a), float(b), int(n)
    except ValueError:
        raise UsageError(f"a range must be a:b:n (e.g. 2.1:2.4:7), got {text!r}") from None
    if n < 2 or not a < b:
        raise UsageError(f"a range a:b:n needs a < b and n >= 2, got {text!r}")
    return a, b, n


def cmd_soliton_family(args) -> int:
    import numpy as np

    from . import soliton
    from .output import atomic_text

    params = _parameters(args)
    a, b, n = _range(args.h0_range)
    if a <= 0:
        raise UsageError(f"--h0-range must be positive thicknesses, got {args.h0_range!r}")
    _prepare_out(args.out, False, args.force, names=("family.csv", "family.png"))
    values = np.linspace(a, b, n)
    start = None
    for h0 in values[np.argsort(np.abs(values - values.mean()))]:  # start near the middle
        try:
            start = soliton.find_soliton(params, float(h0), dx=args.dx)
            break
        except soliton.SolitonError as exc:
            print(f"  h0 = {h0:.4g}: {exc}", file=sys.stderr)
    if start is None:
        print("error: no soliton found for any h0 in the range", file=sys.stderr)
        return 1
    fam = soliton.family(start, values)
    os.makedirs(args.out, exist_ok=True)
    V_m = soliton.velocity_slope(fam)
    rows = "\n".join(f"{s.h0!r},{s.m!r},{s.V!r},{s.h_max!r},{s.h_minus!r},{s.front_width!r},{float(v)!r}"
                     for s, v in zip(fam, V_m))
    atomic_text(os.path.join(args.out, "family.csv"), "h0,m,V,h_max,h_minus,front_width,V_m\n" + rows + "\n")
    soliton.plot_family(fam, os.path.join(args.out, "family.png"))
    missing = [f"{v:.4g}" for v in values if not any(abs(s.h0 - v) < 1e-9 for s in fam)]
    print(f"family: {len(fam)} solitons, h0 in [{fam[0].h0:.4g}, {fam[-1].h0:.4g}],"
          f" m in [{min(s.m for s in fam):.4g}, {max(s.m for s in fam):.4g}]"
          + (f"; none found at h0 = {', '.join(missing)}" if missing else "")
          + f"\n  written: {os.path.join(args.out, 'family.csv')}, family.png")
    return 0


STABILITY_NAMES = ("stability.json", "dispersion.csv", "dispersion.png")
SCAN_NAMES = ("scan.csv", "scan.json", "scan.png")


def cmd_stability(args) -> int:
    import json

    import numpy as np

    from . import soliton, stability
    from .output import atomic_text

    params = _parameters(args)
    _check_soliton_args(args)
    a, b, n = _range(args.q)
    if a < 0:
        raise UsageError(f"--q must be wavenumbers >= 0, got {args.q!r}")
    _prepare_out(args.out, False, args.force, names=STABILITY_NAMES)
    qs = np.linspace(a, b, n)
    try:
        s = soliton.reach(params, h0=args.h0, m=args.m, dx=args.dx, x_min=args.x_min, dx_front=args.dx_front)
        res = stability.analyze(s, qs)
    except (soliton.SolitonError, stability.StabilityError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    os.makedirs(args.out, exist_ok=True)
    info = dict(res.summary(), dx=args.dx, x_min=args.x_min)
    atomic_text(os.path.join(args.out, "stability.json"), json.dumps(info, indent=2) + "\n")
    atomic_text(os.path.join(args.out, "dispersion.csv"), res.csv())
    stability.plot_dispersion(res, os.path.join(args.out, "dispersion.png"))
    print(f"stability of the soliton m = {s.m:.5g}, h0 = {s.h0:.5g}, V = {s.V:.5g}:\n"
          f"  q* = {res.q_star:.5g}, lambda* = {res.lambda_star:.5g}; translation mode lambda(0) = {res.goldstone:.1e}\n"
          f"  reduced theory: zeta1 = {res.reduced.zeta1:.4g}, zeta2 = {res.reduced.zeta2:.4g}, tau = {res.reduced.tau:.4g},"
          f" V_m = {res.reduced.V_m:.4g}; 2 V_h zeta1 / V = {res.reduced.criterion:.3g}"
          f" ({'unstable' if res.reduced.criterion > 1 else 'stable'} by Eq. 14)\n"
          f"  written: {os.path.join(args.out, 'stability.json')}, dispersion.csv, dispersion.png")
    return 0


def cmd_stability_scan(args) -> int:
    import json

    import numpy as np

    from . import soliton, stability
    from .output import atomic_text

    params = _parameters(args)
    _check_soliton_args(args)
    a, b, n = _range(args.alpha_range)
    if a <= 0:
        raise UsageError(f"--alpha-range must be positive, got {args.alpha_range!r}")
    qa, qb, qn = _range(args.q)
    if qa < 0:
        raise UsageError(f"--q must be wavenumbers >= 0, got {args.q!r}")
    _prepare_out(args.out, False, args.force, names=SCAN_NAMES)
    try:
        scan = stability.scan_alpha(params, np.linspace(a, b, n), args.m, np.linspace(qa, qb, qn),
                                    dx=args.dx, x_min=args.x_min, dx_front=args.dx_front,
                                    progress=lambda row: print(f"  alpha = {row['alpha']:.4g}: q* = {row['q_star']:.4g},"
                                                               f" lambda* = {row['lambda_star']:.3g}", file=sys.stderr))
    except (soliton.SolitonError, stability.StabilityError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    os.makedirs(args.out, exist_ok=True)
    cols = list(scan["rows"][0])
    text = ",".join(cols) + "\n" + "\n".join(",".join(repr(float(r[c])) for c in cols) for r in scan["rows"]) + "\n"
    atomic_text(os.path.join(args.out, "scan.csv"), text)
    meta = {k: v for k, v in scan.items() if k != "rows"}
    atomic_text(os.path.join(args.out, "scan.json"), json.dumps(meta, indent=2) + "\n")
    stability.plot_scan(scan, os.path.join(args.out, "scan.png"))
    print(f"scan over alpha at m = {args.m:g}: alpha_c = {scan['alpha_c']} (numerical, where lambda ~ c q^2 changes sign),"
          f" {scan['alpha_c_reduced']} (reduced criterion 2 V_h zeta1 / V = 1)\n"
          f"  written: {os.path.join(args.out, 'scan.csv')}, scan.json, scan.png")
    return 0


def cmd_analyze(args) -> int:
    from . import render

    if not os.path.isdir(args.dir):
        raise UsageError(f"no run directory {args.dir}")
    try:
        out = render.analyze(args.dir, args.threshold, args.field)
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None
    rows = out["rows"]
    last = rows[-1]
    rate = render.growth_rate([r["t"] for r in rows], [r["x0_rms"] for r in rows])
    print(f"analyzed {len(rows)} frames (t = {rows[0]['t']:g} .. {last['t']:g}): at the end x0 mean {last['x0_mean']:.5g},"
          f" rms {last['x0_rms']:.3g}, dominant q {last['x0_q_dominant']:.4g}, {int(last['fingers'])} fingers;"
          f" rms growth rate over the second half {rate:.3g}\n"
          f"  written: {os.path.join(args.dir, 'front_frames.csv')}, front_frames.npz")
    return 0


def cmd_render(args) -> int:
    from . import render

    if not os.path.isdir(args.dir):
        raise UsageError(f"no run directory {args.dir}")
    try:
        times = [float(t) for t in args.times.split(",")] if args.times else []
    except ValueError:
        raise UsageError(f"--times must be comma-separated numbers, got {args.times!r}") from None
    try:
        entries = render.series(args.dir)
    except FileNotFoundError as exc:
        raise UsageError(str(exc)) from None
    if not times:
        times = [entries[0][0], entries[len(entries) // 2][0], entries[-1][0]]
    written = render.frames(args.dir, times)
    plots = render.front_plots(args.dir)
    written.append(plots["path"])
    if args.gif:
        written.append(render.animation(args.dir))
    print("written: " + ", ".join(written) + f"\n  rms growth rate over the second half: {plots['growth_rate']:.3g}")
    return 0


def _parameter_flags(parser):
    """--alpha --delta0 --beta --phi, defaulting to the model's Parameters."""
    from dataclasses import fields

    from .model import Parameters
    for f in fields(Parameters):
        parser.add_argument(f"--{f.name}", type=float, default=f.default)


def _parameters(args):
    from .model import Parameters
    return Parameters(alpha=args.alpha, phi=args.phi, delta0=args.delta0, beta=args.beta)


def _soliton_flags(parser, which: bool = True, x_min: float = -200.0):
    """The model parameters, (--h0 | --m), the line mesh, and --out/--force."""
    _parameter_flags(parser)
    if which:
        group = parser.add_mutually_exclusive_group(required=True)
        group.add_argument("--h0", type=float, help="deposit thickness")
        group.add_argument("--m", type=float, help="trapped mass (h0 is then found)")
    parser.add_argument("--dx", type=float, default=0.25)
    parser.add_argument("--x-min", type=float, default=x_min,
                        help="rear end of the line (front at 0); large m needs a longer tail")
    parser.add_argument("--dx-front", type=float, default=None,
                        help="finer spacing in the band -10 < x < 5 around the front (shock-like solitons)")
    parser.add_argument("--out", required=True)
    parser.add_argument("--force", action="store_true", help="replace this command's results in a non-empty DIR")


def cmd_mesh(args) -> int:
    from . import chutes

    if args.name not in chutes.CHUTES:
        raise UsageError(f"unknown chute {args.name!r}; available: {', '.join(chutes.CHUTES)}")
    if not args.out.endswith(".msh"):
        raise UsageError(f"--out must be a .msh file, got {args.out!r}")
    if os.path.exists(args.out) and not args.force:
        raise UsageError(f"{args.out} exists; use --force to replace it")
    dims = {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            dims[key] = float(value)
        except ValueError:  # also a missing "=" (empty value)
            raise UsageError(f"--set expects name=number, got {item!r}") from None
    dom = chutes.build(args.name, args.size, path=args.out, **dims)
    print(f"{dom.describe()}\n  written: {args.out}")
    return 0


CONVERGENCE_NAMES = ("convergence.csv", "convergence.png")


def _levels(text: str, kind):
    try:
        vals = [kind(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"--levels must be comma-separated {kind.__name__}s, got {text!r}") from None
    if len(vals) < 2 or any(v <= 0 for v in vals) or any(b <= a for a, b in zip(vals, vals[1:])):
        raise UsageError(f"--levels needs at least two increasing positive values, got {text!r}")
    return vals


def cmd_convergence(args) -> int:
    from . import verification as V

    progress = lambda row: print("  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                                  for k, v in row.items() if k in ("quantity", "size", "dt", "dofs",
                                                                                   "L2_h", "L2_A", "value", "seconds")),
                                 file=sys.stderr)
    if args.study == "self":
        if args.levels or args.mesh:
            raise UsageError("--levels and --mesh apply to --study space|time, not self")
    else:
        levels = _levels(args.levels, int) if args.levels else None
        if args.study == "space" and (args.mesh or "structured") == "unstructured" and levels:
            bad = [n for n in levels if n < 8 or n & (n - 1)]
            if bad:
                raise UsageError(f"--mesh unstructured: levels must be 8 times a power of 2 (8,16,32,...), got {bad}")
    _prepare_out(args.out, False, args.force, names=CONVERGENCE_NAMES)
    kind = args.mesh or "structured"
    if args.study == "space":
        st = V.space_study(kind, **({"levels": levels} if levels else {}), progress=progress)
    elif args.study == "time":
        st = V.time_study(**({"steps": levels} if levels else {}), kind=kind, progress=progress)
    else:
        st = V.self_study(progress=progress)
    os.makedirs(args.out, exist_ok=True)
    V.write_csv(st, os.path.join(args.out, "convergence.csv"))
    V.plot(st, os.path.join(args.out, "convergence.png"))
    print(st.table())
    print(f"  written: {os.path.join(args.out, 'convergence.csv')}, convergence.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="fem-avalanche", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="time-dependent run from a TOML config")
    run.add_argument("config", help="TOML file ([mesh], [parameters], [initial], [time], [solver], [output])")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                     help="override one config entry (repeatable)")
    run.add_argument("--restart", action="store_true", help="continue from DIR/checkpoint.npz")
    run.add_argument("--force", action="store_true", help="replace the results in a non-empty DIR")
    run.set_defaults(func=cmd_run)

    sol = sub.add_parser("soliton", help="steady travelling soliton (co-moving frame, Newton)")
    _soliton_flags(sol, x_min=-120.0)
    sol.set_defaults(func=cmd_soliton)

    fam = sub.add_parser("soliton-family", help="the soliton family over a range of h0, with a Fig. 1-like plot")
    _parameter_flags(fam)
    fam.add_argument("--h0-range", required=True, metavar="A:B:N")
    fam.add_argument("--dx", type=float, default=0.25)
    fam.add_argument("--out", required=True)
    fam.add_argument("--force", action="store_true")
    fam.set_defaults(func=cmd_soliton_family)
    stab = sub.add_parser("stability", help="transverse growth rate lambda(q) of a soliton (paper Fig. 2)")
    _soliton_flags(stab)
    stab.add_argument("--q", default="0:0.3:61", metavar="A:B:N", help="wavenumbers (default 0:0.3:61)")
    stab.set_defaults(func=cmd_stability)

    scan = sub.add_parser("stability-scan", help="optimal wavenumber q*(alpha) and alpha_c at fixed m (Fig. 2 inset)")
    _soliton_flags(scan, which=False)
    scan.add_argument("--alpha-range", required=True, metavar="A:B:N")
    scan.add_argument("--m", type=float, default=102.0, help="trapped mass, held fixed (default 102)")
    scan.add_argument("--q", default="0:0.2:41", metavar="A:B:N")
    scan.set_defaults(func=cmd_stability_scan)
    an = sub.add_parser("analyze", help="front analysis of every saved frame of a run (front_frames.csv/.npz)")
    an.add_argument("dir", help="run directory (fields.pvd, config.toml)")
    an.add_argument("--threshold", type=float, default=None, help="front threshold (default: the run's)")
    an.add_argument("--field", choices=("A", "h"), default=None, help="front in A or in h - h0 (default: the run's)")
    an.set_defaults(func=cmd_analyze)

    rd = sub.add_parser("render", help="pictures of a run: grey-coded h frames, front plots, optional GIF")
    rd.add_argument("dir", help="run directory")
    rd.add_argument("--times", default="", help="comma-separated times (nearest saved frames), e.g. 170,300,500")
    rd.add_argument("--gif", action="store_true", help="also write h.gif of all frames")
    rd.set_defaults(func=cmd_render)

    ms = sub.add_parser("mesh", help="mesh a chute geometry with gmsh (straight, converging, cylinder, wedge, curved)")
    ms.add_argument("name", help="chute: straight, converging, cylinder, wedge, curved")
    ms.add_argument("--size", type=float, default=1.0, help="element size (refined to size/3 near obstacles)")
    ms.add_argument("--set", action="append", default=[], metavar="DIM=VALUE",
                    help="change a dimension, e.g. L=200 or r=8 (repeatable)")
    ms.add_argument("--out", required=True, help="output .msh file")
    ms.add_argument("--force", action="store_true", help="replace an existing file")
    ms.set_defaults(func=cmd_mesh)

    cv = sub.add_parser("convergence", help="verification: observed orders of convergence (manufactured solution,"
                                           " or self-convergence)")
    cv.add_argument("--study", choices=("space", "time", "self"), required=True)
    cv.add_argument("--mesh", choices=("structured", "unstructured", "walled"), default=None,
                    help="space/time: periodic structured (default), periodic gmsh (refined uniformly), four walls")
    cv.add_argument("--levels", default="", help="space: cells per side (default 8,16,32,64);"
                                                 " time: steps to t = 1 (default 4,8,16,32)")
    cv.add_argument("--out", required=True)
    cv.add_argument("--force", action="store_true")
    cv.set_defaults(func=cmd_convergence)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (config_mod.ConfigError, MeshError, UsageError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
