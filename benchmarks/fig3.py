"""Wall time of the paper's Fig. 3 run (examples/fig3.toml, 600 x 450 periodic, to t = 500).

    python benchmarks/fig3.py --dx 1.5 --t-end 20 --out /tmp/fig3_bench    # run a segment
    python benchmarks/fig3.py --adapt 0.5 --t-end 20 --out /tmp/fig3_ad     # adaptive, dx_min 0.5
    python benchmarks/fig3.py --from runs/fig3                              # summarize a run

Prints the mesh size, the steps taken, the average dt, Newton iterations per step, Krylov
iterations per Newton iteration, the wall time, and the wall time extrapolated to t = 500 at the
average cost per unit of simulated time of the part run. The step size is set first by the
front crossing mesh nodes, later also by the growing avalanche and its fingers (in the dx = 2
run it fell from 0.25 to 0.08), so a part run underestimates the whole. Measured runs, and the
resolution they would need: docs/fingering.md.
"""
import argparse
import csv
import os
import sys

from fem_avalanche.config import loader as config
from fem_avalanche.runner.simulation import Simulation

HERE = os.path.dirname(os.path.abspath(__file__))
FIG3 = os.path.join(HERE, "..", "examples", "fig3.toml")


def summarize(run_dir: str, t_full: float = 500.0) -> dict:
    with open(os.path.join(run_dir, "diagnostics.csv")) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{run_dir}: diagnostics.csv has no steps")
    cfg = config.load(os.path.join(run_dir, "config.toml"))
    m = cfg.mesh
    t, wall = float(rows[-1]["t"]), float(rows[-1]["wall_seconds"])
    newton = sum(int(r["newton_iterations"]) for r in rows)
    krylov = sum(int(r["krylov_iterations"]) for r in rows)
    if "nodes" in rows[0]:  # a run of this version: the mesh of each step (adaptive: changing)
        counts = [int(float(r["nodes"])) for r in rows]
        nodes, nodes_max = round(sum(counts) / len(counts)), max(counts)
    else:
        nodes = nodes_max = round(m.Lx / m.dx) * round(m.Ly / (m.dy or m.dx))
    dx = cfg.adapt.dx_min if cfg.adapt.enabled else m.dx
    return dict(dx=dx, adaptive=int(cfg.adapt.enabled), nodes_mean=nodes, nodes_max=nodes_max,
                uniform_nodes=round(m.Lx / dx) * round(m.Ly / dx), t=t, steps=len(rows), dt_mean=t / len(rows),
                newton_per_step=newton / len(rows), krylov_per_newton=krylov / max(newton, 1),
                wall_s_per_time=wall / t, wall_min=wall / 60, wall_min_t500=wall / t * t_full / 60)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="run_dir", help="summarize an existing run directory")
    ap.add_argument("--dx", type=float, default=1.5)
    ap.add_argument("--adapt", type=float, metavar="DX_MIN", help="an adaptive mesh, dx_min DX_MIN, dx_max 4")
    ap.add_argument("--t-end", type=float, default=20.0)
    ap.add_argument("--out", default="fig3_bench")
    args = ap.parse_args(argv)
    if args.run_dir is None:
        if os.path.exists(args.out) and os.listdir(args.out):
            raise SystemExit(f"--out {args.out} is not empty; choose another directory")
        sets = [f"mesh.dx={args.dx}", f"time.t_end={args.t_end}", f"output.interval={args.t_end}"]
        if args.adapt:
            sets += ["adapt.enabled=true", f"adapt.dx_min={args.adapt}", "adapt.dx_max=4.0"]
        cfg = config.load(FIG3, sets)
        Simulation(cfg).run(args.out)
        args.run_dir = args.out
    row = summarize(args.run_dir)
    print(" ".join(f"{k:>16}" for k in row))
    print(" ".join(f"{v:>16.4g}" if isinstance(v, float) else f"{v:>16}" for v in row.values()))


if __name__ == "__main__":
    sys.exit(main())
