"""Where a resolved run's time goes, and how close its answer is: Fig. 3 as shipped, per part.

    [mpirun -n N] python benchmarks/time_to_answer.py run --out DIR [--t-end 500] [--set K=V ...] [--stop-file F]
    python benchmarks/time_to_answer.py report DIR [--window 150:300]

``run``: examples/fig3_adaptive.toml (as shipped, or with ``--set``) into DIR, with a clock on
each part of the work, summed over the run on every rank: the residual and Jacobian assembly,
the linear solver's set-up (AMG hierarchies: pyamg, or PETSc's fieldsplit BoomerAMG) and its
Krylov iterations (with PETSc, copying rows into PETSc and gathering the solution too), the
adaptations (new mesh, transfer, the new system), the records (diagnostics, front, frames,
checkpoints) and the rest (the time step's vector work, the error control). DIR/parts.json
holds them per rank. Then ``report``.

``report``: of a run directory (timed here or not): steps, rejected steps, Newton and Krylov
iterations, what limited each step (``dt_max``, an output time, a rejection, or accuracy: the
error controller), the adaptations' count and seconds, the parts if DIR/parts.json is there, and
the planar front's speed error at the run's resolution: the same set-up on a strip 2 wide without
noise (benchmarks/planar_front.py's strip; the 2D avalanche moves as it does until it fingers)
at the run's adapt.dx_min and scheme, its speed over ``--window`` against the converged planar
value (docs/accuracy.md, "The planar front"). It writes DIR/time_to_answer.json.
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import planar_front  # noqa: E402  (benchmarks/planar_front.py: the strip)

import fem_avalanche as fa  # noqa: E402
from fem_avalanche import ranks  # noqa: E402
from fem_avalanche.config import loader  # noqa: E402
from fem_avalanche.errors import watch_stop_file  # noqa: E402
from fem_avalanche.runner.analysis import fit_slope  # noqa: E402
from fem_avalanche.runner.output import read_diagnostics  # noqa: E402

FIG3 = os.path.join(HERE, "..", "examples", "fig3_adaptive.toml")
# the planar front's converged speeds (the lumped scheme extrapolated from five sizes down to
# dx_min = 0.0625; docs/adaptive.md and docs/accuracy.md), by window of t
PLANAR = {(50.0, 100.0): 2.681, (100.0, 150.0): 3.048, (150.0, 300.0): 3.361}
PARTS = ("assembly", "linear_setup", "krylov", "petsc_copy_gather", "adaptation", "records", "other")
SECONDS = dict.fromkeys(PARTS, 0.0)


NESTED = [0.0]  # seconds of clocked calls inside the one running: each part counts its own time only


def _clocked(cls, name: str, part: str) -> None:
    """cls.name, its own time (less that of the clocked calls it makes) into SECONDS[part]."""
    inner = getattr(cls, name)

    def timed(*args, **kwargs):
        outer, NESTED[0] = NESTED[0], 0.0
        start = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            spent = time.perf_counter() - start
            SECONDS[part] += spent - NESTED[0]
            NESTED[0] = outer + spent

    setattr(cls, name, timed)


def install_clocks() -> None:
    from fem_avalanche.runner import observers
    from fem_avalanche.runner.adaptive import AdaptiveMesh
    from fem_avalanche.solver.assembly import P1System
    from fem_avalanche.solver.linalg import LinearSolver

    _clocked(P1System, "evaluate", "assembly")
    _clocked(LinearSolver, "_hierarchies", "linear_setup")
    _clocked(LinearSolver, "_gmres", "krylov")
    _clocked(LinearSolver, "_direct", "krylov")  # a direct solve: factorization and solve
    _clocked(AdaptiveMesh, "adapt", "adaptation")
    _clocked(AdaptiveMesh, "due", "adaptation")  # the check after every step
    for cls in (observers.FrontRecord, observers.Diagnostics, observers.Series, observers.Checkpoints):
        for name in ("step", "output", "remeshed"):
            _clocked(cls, name, "records")


def petsc_parts() -> dict:
    try:
        from fem_avalanche.solver import petsc
    except ImportError:
        return {}
    s = petsc.SECONDS
    return dict(linear_setup=s.get("pc_setup", 0.0), krylov=s.get("ksp_solve", 0.0),
                petsc_copy_gather=s.get("copy", 0.0) + s.get("gather", 0.0) + s.get("layout", 0.0))


def run(args) -> bool:
    """The run, clocked; True if it was stopped before t_end (continue it with --restart)."""
    install_clocks()
    cfg = loader.load(FIG3, [f"time.t_end={args.t_end}"] + args.set)
    sim = fa.Simulation(cfg)
    watch_stop_file(args.stop_file)
    start, stopped = time.perf_counter(), False
    try:
        sim.run(args.out, restart=args.restart)
    except fa.RunError as exc:  # a stop (the file, a signal): the state is saved, the parts so far kept
        stopped = True
        if ranks.is_root():
            print(f"stopped: {exc}", flush=True)
    total = time.perf_counter() - start
    parts = dict(SECONDS)
    for k, v in petsc_parts().items():
        parts[k] += v
    parts["other"] = total - sum(v for k, v in parts.items() if k != "other")
    mine = dict(rank=ranks.rank(), total=total, **parts)
    c = ranks.comm()
    every = c.gather(mine) if c is not None else [mine]
    if ranks.is_root():
        with open(os.path.join(args.out, "parts.json"), "w") as f:
            json.dump(dict(ranks=len(every), stopped=stopped, per_rank=every), f, indent=1)
    return stopped


def limits(run_dir: str, cfg) -> dict:
    """What limited each accepted step, the first that applies: dt_max, an output time it landed
    on, a rejection before it, or else the error controller (accuracy); counts."""
    d = read_diagnostics(os.path.join(run_dir, "diagnostics.csv"))
    dt, t = d["dt"], d["t"]
    interval = cfg.output.interval
    on_output = np.abs(t / interval - np.round(t / interval)) < 1e-9 * max(1.0, t.max() / interval)
    at_max = dt >= cfg.time.dt_max * (1 - 1e-9)
    rejected = d["rejected"] > 0
    accuracy = ~(on_output | at_max | rejected)
    return dict(steps=len(t), rejected=int(d["rejected"].sum()), newton=int(d["newton_iterations"].sum()),
                krylov=int(d["krylov_iterations"].sum()), dt_mean=float(t[-1] - t[0] + dt[0]) / len(t),
                dt_median=float(np.median(dt)), limited_by_dt_max=int(at_max.sum()),
                limited_by_output=int((on_output & ~at_max).sum()),
                after_rejection=int((rejected & ~on_output & ~at_max).sum()),
                limited_by_accuracy=int(accuracy.sum()), nodes_mean=float(d["nodes"].mean()),
                nodes_max=int(d["nodes"].max()), wall_s=float(d["wall_seconds"][-1]), t_end=float(t[-1]))


def planar_error(run_dir: str, out: str, window) -> dict:
    """The planar front (planar_front.STRIP) of the run's config, at its adapt.dx_min and scheme,
    on one process: its speed over ``window`` against PLANAR."""
    a, b = window
    sets = planar_front.STRIP + [f"time.t_end={b}", f"output.interval={b}", "solver.backend=scipy"]
    strip = loader.load(os.path.join(run_dir, "config.toml"), sets)
    if not os.path.exists(os.path.join(out, "diagnostics.csv")):
        fa.Simulation(strip).run(out)
    d = read_diagnostics(os.path.join(out, "diagnostics.csv"))
    V = fit_slope(d["t"], d["centroid_x_mean"], t_from=a, t_to=b)
    ref = PLANAR.get((float(a), float(b)), math.nan)
    return dict(window=[a, b], dx_min=strip.adapt.dx_min, V=V, V_converged=ref, error=V / ref - 1,
                nodes_mean=float(d["nodes"].mean()))


def report(args) -> dict:
    cfg = loader.load(os.path.join(args.dir, "config.toml"))
    row = dict(limits(args.dir, cfg))
    adapt = os.path.join(args.dir, "adaptations.csv")
    if os.path.exists(adapt):
        a = np.genfromtxt(adapt, delimiter=",", names=True, ndmin=1)
        row.update(adaptations=int(a.size), adaptation_s=float(np.sum(a["seconds"])) if a.size else 0.0)
    path = os.path.join(args.dir, "parts.json")
    parts = json.load(open(path)) if os.path.exists(path) else None
    window = tuple(float(v) for v in args.window.split(":"))
    row["planar"] = None if args.no_planar else planar_error(args.dir, os.path.join(args.dir, "planar_strip"), window)
    print(f"{args.dir}: t = {row['t_end']:g}, {row['steps']} steps ({row['rejected']} rejected), Newton"
          f" {row['newton']}, Krylov {row['krylov']}, mean dt {row['dt_mean']:.4g}, nodes {row['nodes_mean']:.0f}"
          f" mean / {row['nodes_max']} max, wall {row['wall_s'] / 60:.1f} min")
    print(f"steps limited by: accuracy {row['limited_by_accuracy']}, dt_max {row['limited_by_dt_max']},"
          f" an output time {row['limited_by_output']}, a rejection before {row['after_rejection']}")
    if parts:
        print("| rank | total | " + " | ".join(PARTS) + " |")
        print("|---" * (len(PARTS) + 2) + "|")
        for p in parts["per_rank"]:
            print(f"| {p['rank']} | {p['total']:.1f} | " + " | ".join(f"{p[k]:.1f}" for k in PARTS) + " |")
    if row["planar"]:
        pl = row["planar"]
        print(f"planar front at dx_min = {pl['dx_min']:g}: V({pl['window'][0]:g}-{pl['window'][1]:g}) ="
              f" {pl['V']:.5g} against {pl['V_converged']:g} converged: {pl['error']:+.2%}")
    row["parts"] = parts
    with open(os.path.join(args.dir, "time_to_answer.json"), "w") as f:
        json.dump(row, f, indent=1)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", required=True)
    r.add_argument("--t-end", type=float, default=500.0)
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    r.add_argument("--restart", action="store_true", help="continue DIR's run (the parts then count this part only)")
    r.add_argument("--stop-file", help="stop when this file appears: the state saved, the parts so far written")
    r.add_argument("--window", default="150:300", help="the planar front's window of t")
    r.add_argument("--no-planar", action="store_true")
    p = sub.add_parser("report")
    p.add_argument("dir")
    p.add_argument("--window", default="150:300", help="the planar front's window of t (150:300, 100:150, 50:100)")
    p.add_argument("--no-planar", action="store_true")
    args = ap.parse_args(argv)
    stopped = False
    if args.what == "run":
        stopped = run(args)
        args.dir = args.out
        if ranks.size() > 1:  # the strip is a one-process run: from the MPI job, only the rest
            args.no_planar = True
            if ranks.is_root():
                print(f"the planar front: python benchmarks/time_to_answer.py report {args.dir} (one process)")
    if ranks.is_root():
        report(args)
    return 1 if stopped else 0


if __name__ == "__main__":
    sys.exit(main())
