"""``run``, ``analyze``, ``render``, ``mesh`` and ``convergence``: thin commands over the library."""
from __future__ import annotations

import logging
import os
import sys
import time

import numpy as np

from .. import ranks
from ..config import loader as config_mod
from ..config.ranges import parse_levels
from ..config.settings import SECTIONS
from ..constants import DEAD_A
from ..errors import watch_stop_file
from ..files import ADAPTATIONS, CONFIG, DIAGNOSTICS, PVD, RANKS
from ..meshing import chutes
from ..progress import LOGGER
from ..runner.analysis import LINEAR_RMS
from ..runner.output import read_diagnostics
from ..runner.simulation import Simulation
from ..study import refinement, studies
from ..viz import render
from .common import UsageError, scheme_flags, scheme_of


class LongRunWarning(logging.Handler):
    """Shows ``warning`` (mpirun may kill the ranks before they save) once the run has taken, or
    is estimated from its steps to take, more than LONG_RUN seconds: a short run loses little."""

    def __init__(self, warning: str):
        super().__init__(logging.INFO)
        self.warning, self.start, self.shown = warning, time.perf_counter(), False
        self.t0: float | None = None  # the first step's time (a restart's is not 0)

    def emit(self, record) -> None:
        data = getattr(record, "data", None)
        if self.shown or getattr(record, "event", None) != "step" or not data:
            return
        t, t_end = float(data["row"]["t"]), float(data["t_end"])
        t0 = self.t0 = t if self.t0 is None else self.t0
        spent = time.perf_counter() - self.start
        left = spent * (t_end - t) / (t - t0) if t > t0 else 0.0
        if spent >= LONG_RUN or (spent >= 2.0 and left > LONG_RUN):
            self.shown = True
            print(f"warning: {self.warning}", file=sys.stderr, flush=True)


LONG_RUN = 60.0  # seconds of a run beyond which a stop that kills it before it saves costs work


def cmd_run(args) -> int:
    if not args.restart and os.path.abspath(args.config) == os.path.abspath(os.path.join(args.out, CONFIG)):
        raise UsageError(f"{args.config} is the config.toml a run into {args.out} writes: copy it out of --out first")
    if args.stop_file:  # decided once for all MPI ranks: the file may appear while they start
        ranks.on_root(_absent_stop_file, args.stop_file)
    cfg = config_mod.load(args.config, args.set)
    sim = Simulation(cfg)  # mesh, fields and initial state checked before anything is touched
    warning = None if args.stop_file else ranks.stop_warning()
    watcher = LongRunWarning(warning) if warning else None
    if watcher:
        LOGGER.addHandler(watcher)
    watch_stop_file(os.path.abspath(args.stop_file) if args.stop_file else None)
    try:
        s = sim.run(args.out, restart=args.restart, overwrite=args.force)
    finally:
        watch_stop_file(None)
        if watcher:
            LOGGER.removeHandler(watcher)
    d = read_diagnostics(os.path.join(args.out, DIAGNOSTICS))
    if np.any(d["flux_in"] != 0) or np.any(d["flux_out"] != 0):  # an open domain: the balance is what counts
        mass = f"mass balance {d['mass_balance'][-1]:+.2e} (the mass itself changed by {s.mass_drift:+.2e})"
    else:
        mass = f"mass drift {s.mass_drift:+.2e}"
    dead = np.flatnonzero(d["A_max"] < DEAD_A)
    motion = (f"the avalanche stopped at t = {d['t'][dead[0]]:.4g} (max A < {DEAD_A:g})" if len(dead)
              else f"front speed {s.front_speed:.4g}")
    print(f"done: t = {s.t:g} in {s.steps} steps ({s.rejected} rejected), {s.wall_seconds:.1f} s wall\n"
          f"  {mass}; h in [{s.h_min:.4g}, {s.h_max:.4g}]; A_max {s.A_max:.4g}"
          f" (min before clipping {s.A_min_raw:.1e})\n"
          f"  {motion}; Newton {s.newton_per_step:.2f}/step,"
          f" Krylov {s.krylov_per_step:.1f}/step\n"
          f"  output: {os.path.join(args.out, PVD)} (open in ParaView), {DIAGNOSTICS}")
    if s.ranks is not None:
        def span(key, fmt="d"):
            values = [r[key] for r in s.ranks]
            return f"{min(values):{fmt}}-{max(values):{fmt}}"
        count = f"{len(s.ranks)} rank{'s' if len(s.ranks) > 1 else ''}"
        print(f"  {count}: owned nodes {span('owned_nodes')}, ghosts {span('ghost_nodes')},"
              f" peak memory {span('peak_memory_mb', '.0f')} MB ({RANKS})")
    if s.adaptations is not None:
        print(f"  {s.adaptations} adaptations ({ADAPTATIONS}); largest transfer error"
              f" {s.transfer_error_max:.2g} of the step's tolerance")
    return 0


def _absent_stop_file(path: str) -> None:
    if os.path.lexists(path):
        raise UsageError(f"--stop-file {path} exists already: the run would stop after its first step")


def _rate(rate: float) -> str:
    lo, hi = LINEAR_RMS
    if np.isnan(rate):
        return f"no growth rate: the rms of x0 never grew through [{lo:g}, {hi:g}] grains (no transverse modulation)"
    return f"growth rate of the rms of x0 while in [{lo:g}, {hi:g}] grains: {rate:.3g}"


def cmd_analyze(args) -> int:
    out = render.analyze(args.dir, args.threshold, args.field)
    rows = out.rows
    last = rows[-1]
    print(f"analyzed {len(rows)} frames (t = {rows[0]['t']:g} .. {last['t']:g}):"
          f" at the end x0 mean {last['x0_mean']:.5g},"
          f" rms {last['x0_rms']:.3g}, dominant q {last['x0_q_dominant']:.4g}, {int(last['fingers'])} fingers;"
          f" {_rate(out.growth_rate)}\n"
          f"  written: {os.path.join(args.dir, 'front_frames.csv')}, front_frames.npz")
    return 0


def cmd_render(args) -> int:
    if not os.path.isdir(args.dir):
        raise UsageError(f"no run directory {args.dir}")
    try:
        times = [float(t) for t in args.times.split(",")] if args.times else []
    except ValueError:
        raise UsageError(f"--times must be comma-separated numbers, got {args.times!r}") from None
    done = render.render(args.dir, times, gif=args.gif, dark=args.dark, pdf=args.pdf)
    print("written: " + ", ".join(done.paths) + f"\n  {_rate(done.growth_rate)}")
    return 0


def cmd_mesh(args) -> int:
    dims = {}
    for item in args.set:
        key, _, value = item.partition("=")
        try:
            dims[key] = float(value)
        except ValueError:  # also a missing "=" (empty value)
            raise UsageError(f"--set expects name=number, got {item!r}") from None
    dom = chutes.mesh(args.name, args.out, args.size, overwrite=args.force, **dims)
    print(f"{dom.describe()}\n  written: {args.out}")
    return 0


def cmd_convergence(args) -> int:
    levels = None
    if args.config is None and args.set:
        raise UsageError("--set changes a config: give CONFIG (convergence CONFIG --study space|time)")
    if args.config is not None and args.study == "self":
        raise UsageError("--study self is the shipped self-convergence study; a CONFIG takes space or time")
    if args.levels:
        largest = refinement.LARGEST if args.config else studies.LARGEST.get(args.study, 1)
        levels = parse_levels(args.levels, int, largest, "levels" if args.study != "time" else "steps")
    st = studies.convergence(args.study, args.out, mesh=args.mesh, levels=levels, overwrite=args.force,
                             scheme=scheme_of(args), config=args.config, overrides=args.set)
    print(st.table())
    print(f"  written: {os.path.join(args.out, 'convergence.csv')}, convergence.png")
    return 0


def register(sub, finite) -> None:
    run = sub.add_parser("run", help="time-dependent run from a TOML config")
    run.add_argument("config", help="TOML file (sections " + ", ".join(f"[{name}]" for name in SECTIONS)
                     + "; docs/user-guide.md lists every key)")
    run.add_argument("--out", required=True, help="output directory")
    run.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                     help="override one config entry (repeatable)")
    run.add_argument("--restart", action="store_true", help="continue from DIR/checkpoint.npz")
    run.add_argument("--force", action="store_true", help="replace the results in a non-empty DIR")
    run.add_argument("--stop-file", metavar="PATH", default=None,
                     help="stop as SIGTERM does (state saved, exit 1) once PATH exists, looked for after every"
                          " step: how to stop an MPI job at once (mpirun delays a signal)")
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
    rd.add_argument("--pdf", action="store_true", help="each picture also as PDF")
    rd.add_argument("--dark", action="store_true", help="a dark background (default: light)")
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
    cv.add_argument("config", nargs="?", default=None,
                    help="a run config: its own space or time convergence (the run at 1, 1/2, 1/4 of its mesh size"
                         " or time step; docs/verification.md). Without it, the shipped studies")
    cv.add_argument("--study", choices=("space", "time", "self"), required=True)
    cv.add_argument("--mesh", choices=("structured", "unstructured", "walled"), default=None,
                    help="space/time: periodic structured (default), periodic gmsh (refined uniformly), four walls")
    cv.add_argument("--levels", default="", help="space: cells per side (default 8,16,32,64);"
                                                 " time: steps to t = 1 (default 4,8,16,32);"
                                                 " with CONFIG: the factors its size is divided by (default 1,2,4)")
    cv.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="with CONFIG: override one config entry (repeatable)")
    scheme_flags(cv)
    cv.add_argument("--out", required=True)
    cv.add_argument("--force", action="store_true")
    cv.set_defaults(func=cmd_convergence)
