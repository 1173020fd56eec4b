"""``run``, ``analyze``, ``render``, ``mesh`` and ``convergence``: thin commands over the library."""
from __future__ import annotations

import os

from ..config import loader as config_mod
from ..files import write_csv
from ..runner.output import run_lock
from .common import Progress, UsageError, log, parse_levels, prepare_out

RUN_NAMES = ("fields.pvd", "diagnostics.csv", "config.toml", "checkpoint.npz", "front.npz", "stopped.vtu",
             "adaptations.csv",
             # what analyze/render derived from the old run would be stale
             "front_frames.csv", "front_frames.npz", "front.png", "h.gif")
CONVERGENCE_NAMES = ("convergence.csv", "convergence.png")


def cmd_run(args) -> int:
    from ..runner import simulation
    from ..runner.simulation import RunError, Simulation

    cfg = config_mod.load(args.config, args.set)
    if args.restart:
        saved = os.path.join(args.out, "config.toml")
        if not os.path.isfile(saved):
            raise UsageError(f"--restart: no config.toml in {args.out}")
        diff = config_mod.load(saved).restart_differences(cfg)
        if diff:
            raise UsageError("--restart with a config that changes the run: " + "; ".join(diff))
    sim = Simulation(cfg)  # mesh, fields and initial state checked before anything is touched
    if args.restart:
        prepare_out(args.out, True, False, RUN_NAMES)
        sim.restore(args.out)  # the checkpoint and the files it names, checked
    log(f"mesh: {sim.domain.describe()}")
    if not args.out:
        raise UsageError("--out must name a directory")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise UsageError(f"--out {args.out} exists and is not a directory")
    os.makedirs(args.out, exist_ok=True)
    progress = Progress()
    try:
        with run_lock(args.out):
            prepare_out(args.out, args.restart, args.force, RUN_NAMES, series=True)
            s = sim.run(args.out, restart=args.restart, progress=progress)
    except RunError:
        progress.close()
        raise
    progress.close()
    print(f"done: t = {s['t']:g} in {s['steps']} steps ({s['rejected']} rejected), {s['wall_seconds']:.1f} s wall\n"
          f"  mass drift {s['mass_drift']:+.2e}; h in [{s['h_min']:.4g}, {s['h_max']:.4g}]; A_max {s['A_max']:.4g}"
          f" (min before clipping {s['A_min_raw']:.1e})\n"
          f"  front speed {s['front_speed']:.4g}; Newton {s['newton_per_step']:.2f}/step,"
          f" Krylov {s['krylov_per_step']:.1f}/step\n"
          f"  output: {os.path.join(args.out, 'fields.pvd')} (open in ParaView), diagnostics.csv")
    if "adaptations" in s:
        tol = sim.cfg.adapt.transfer_tol
        print(f"  {s['adaptations']} adaptations (adaptations.csv); largest transfer error"
              f" {s['transfer_error_max']:.2g} of the step's tolerance")
        if tol and s["transfer_error_max"] > tol:
            print(f"warning: a new mesh changed the fields by {s['transfer_error_max']:.2g} tolerances, more than"
                  f" adapt.transfer_tol = {tol:g} allows, after {simulation.KEEP_PASSES} remakes of the mesh"
                  " (see adaptations.csv); lower adapt.dx_max")
    return 0


def _run_dir(path: str) -> str:
    if not os.path.isdir(path):
        raise UsageError(f"no run directory {path}")
    return path


def cmd_analyze(args) -> int:
    from ..runner.analysis import fit_slope
    from ..viz import render

    if args.threshold is not None and not args.threshold > 0:
        raise UsageError(f"--threshold must be > 0, got {args.threshold}")
    out = render.analyze_run(_run_dir(args.dir), args.threshold, args.field)
    rows = out["rows"]
    last = rows[-1]
    rate = fit_slope([r["t"] for r in rows], [r["x0_rms"] for r in rows], log=True, min_points=3)
    print(f"analyzed {len(rows)} frames (t = {rows[0]['t']:g} .. {last['t']:g}):"
          f" at the end x0 mean {last['x0_mean']:.5g},"
          f" rms {last['x0_rms']:.3g}, dominant q {last['x0_q_dominant']:.4g}, {int(last['fingers'])} fingers;"
          f" rms growth rate over the second half {rate:.3g}\n"
          f"  written: {os.path.join(args.dir, 'front_frames.csv')}, front_frames.npz")
    return 0


def cmd_render(args) -> int:
    from ..viz import render

    _run_dir(args.dir)
    try:
        times = [float(t) for t in args.times.split(",")] if args.times else []
    except ValueError:
        raise UsageError(f"--times must be comma-separated numbers, got {args.times!r}") from None
    entries = render.series(args.dir)
    if not times:
        times = [entries[0][0], entries[len(entries) // 2][0], entries[-1][0]]
    written = render.frames(args.dir, times)
    plots = render.front_plots(args.dir)
    written.append(plots["path"])
    if args.gif:
        written.append(render.animation(args.dir))
    print("written: " + ", ".join(written) + f"\n  rms growth rate over the second half: {plots['growth_rate']:.3g}")
    return 0


def cmd_mesh(args) -> int:
    from ..meshing import chutes

    if args.name not in chutes.CHUTES:
        raise UsageError(f"unknown chute {args.name!r}; available: {', '.join(chutes.CHUTES)}")
    if not args.out.endswith(".msh"):
        raise UsageError(f"--out must be a .msh file, got {args.out!r}")
    if os.path.exists(args.out) and not args.force:
        raise UsageError(f"{args.out} exists; use --force to replace it")
    parent = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(parent):
        raise UsageError(f"--out {args.out}: no directory {parent}")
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


def cmd_convergence(args) -> int:
    from ..study import verification
    from ..viz import plots

    def progress(row):
        keep = ("quantity", "size", "dt", "dofs", "L2_h", "L2_A", "value", "seconds")
        log("  " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                             for k, v in row.items() if k in keep))

    if args.study == "self":
        if args.levels or args.mesh:
            raise UsageError("--levels and --mesh apply to --study space|time, not self")
    else:
        largest = 2048 if args.study == "space" else 100_000  # cells per side (4 M nodes), or steps
        levels = parse_levels(args.levels, int, largest) if args.levels else None
        if args.study == "space" and (args.mesh or "structured") == "unstructured" and levels:
            bad = [n for n in levels if n < 8 or n & (n - 1)]
            if bad:
                raise UsageError(f"--mesh unstructured: levels must be 8 times a power of 2 (8,16,32,...), got {bad}")
    prepare_out(args.out, False, args.force, CONVERGENCE_NAMES)
    kind = args.mesh or "structured"
    if args.study == "space":
        st = verification.space_study(kind, **({"levels": levels} if levels else {}), progress=progress)
    elif args.study == "time":
        st = verification.time_study(**({"steps": levels} if levels else {}), kind=kind, progress=progress)
    else:
        st = verification.self_study(progress=progress)
    os.makedirs(args.out, exist_ok=True)
    write_csv(os.path.join(args.out, "convergence.csv"), st.rows, st.columns)
    plots.convergence(st, os.path.join(args.out, "convergence.png"))
    print(st.table())
    print(f"  written: {os.path.join(args.out, 'convergence.csv')}, convergence.png")
    return 0


def register(sub, finite) -> None:
    run = sub.add_parser("run", help="time-dependent run from a TOML config")
    run.add_argument("config", help="TOML file ([mesh], [parameters], [initial], [time], [solver], [output])")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                     help="override one config entry (repeatable)")
    run.add_argument("--restart", action="store_true", help="continue from DIR/checkpoint.npz")
    run.add_argument("--force", action="store_true", help="replace the results in a non-empty DIR")
    run.set_defaults(func=cmd_run)

    an = sub.add_parser("analyze", help="front analysis of every saved frame of a run (front_frames.csv/.npz)")
    an.add_argument("dir", help="run directory (fields.pvd, config.toml)")
    an.add_argument("--threshold", type=finite, default=None, help="front threshold (default: the run's)")
    an.add_argument("--field", choices=("A", "h"), default=None, help="front in A or in h - h0 (default: the run's)")
    an.set_defaults(func=cmd_analyze)

    rd = sub.add_parser("render", help="pictures of a run: grey-coded h frames, front plots, optional GIF")
    rd.add_argument("dir", help="run directory")
    rd.add_argument("--times", default="", help="comma-separated times (nearest saved frames), e.g. 170,300,500")
    rd.add_argument("--gif", action="store_true", help="also write h.gif of all frames")
    rd.set_defaults(func=cmd_render)

    ms = sub.add_parser("mesh", help="mesh a chute geometry with gmsh (straight, converging, cylinder, wedge, curved)")
    ms.add_argument("name", help="chute: straight, converging, cylinder, wedge, curved")
    ms.add_argument("--size", type=finite, default=1.0, help="element size (refined to size/3 near obstacles)")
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
