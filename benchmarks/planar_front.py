"""Self-convergence of the avalanche's front speed: the Fig. 3 set-up on a thin periodic strip.

    python benchmarks/planar_front.py --dx-min 1,0.5,0.25,0.125 --t-end 150 --out DIR   # run each
    python benchmarks/planar_front.py --from DIR                                        # summarize
    python benchmarks/planar_front.py --config CONFIG ...                  # another rectangle's set-up
    python benchmarks/planar_front.py --set scheme.mass_h=consistent ...   # another scheme
    python benchmarks/planar_front.py --as-shipped --dx-min 0.25 --rtol 0.02   # the example's two zones

The strip is examples/fig3_adaptive.toml (or --config) with Ly = 2, dx_max = 2, no noise and
the adaptive mesh on. The example is taken with one fine zone of dx_min where the layer varies
(grad_h 0.05, grad_A 0.02) and time.rtol = atol = 1e-2, as the docs' convergence tables were made
(``--as-shipped``: its own two zones and tolerances, dx_min then swept below its body_dx); another
``--config`` with its own settings. Its front stays
planar: the narrowest transverse wave, 2 pi / 2, is far outside the unstable band (q < 0.1). So
the run is the avalanche of Fig. 3 before it fingers, on the same adaptive meshes, for a few
hundred to a few ten thousand nodes. Its speed is the full domain's to a fraction of a percent
(docs/adaptive.md).

One row per run: dx_min, mean nodes, steps, mean dt, wall time, the speed (least-squares slope
of the mean A-centroid) over t = 50-100, 100-150, 150-300 and 300-500 (nan where the run is
shorter), h_max at t = 150, and, from the third row on, the observed order of the speed over
--key, p = log2(|V(4d) - V(2d)| / |V(2d) - V(d)|), with its Richardson extrapolation
V(d) + (V(d) - V(2d)) / (2^p - 1).
"""
import argparse
import math
import os
import sys

import numpy as np

from fem_avalanche.config import loader as config
from fem_avalanche.errors import InputError
from fem_avalanche.runner.analysis import fit_slope
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.runner.simulation import Simulation
from fem_avalanche.study import verification

HERE = os.path.dirname(os.path.abspath(__file__))
FIG3 = os.path.join(HERE, "..", "examples", "fig3_adaptive.toml")
WINDOWS = ((50.0, 100.0), (100.0, 150.0), (150.0, 300.0), (300.0, 500.0))
STRIP = ["mesh.Ly=2.0", "adapt.enabled=true", "adapt.dx_max=2.0", "initial.noise=0.0"]
# one fine zone with the whole varying layer marked, and time.rtol = 1e-2: the settings of the
# convergence tables of docs/adaptive.md and docs/accuracy.md (--as-shipped: the config's own)
ONE_ZONE = ["adapt.body_dx=0", "adapt.grad_h=0.05", "adapt.grad_A=0.02", "time.rtol=0.01", "time.atol=0.01"]


def summarize(run_dir: str) -> dict:
    d = read_diagnostics(os.path.join(run_dir, "diagnostics.csv"))
    t = d["t"]
    if len(t) == 0:
        raise SystemExit(f"{run_dir}: diagnostics.csv has no steps")
    cfg = config.load(os.path.join(run_dir, "config.toml"))
    row = dict(dx_min=cfg.adapt.dx_min if cfg.adapt.enabled else cfg.mesh.dx, rtol=cfg.time.rtol,
               nodes_mean=round(float(d["nodes"].mean())), steps=len(t), dt_mean=float(t[-1] / len(t)),
               wall_min=float(d["wall_seconds"][-1] / 60))
    for a, b in WINDOWS:  # a window the run has not finished gives nan, not a slope of its first part
        row[f"V_{a:g}_{b:g}"] = fit_slope(t, d["centroid_x_mean"], t_from=a, t_to=b) if t[-1] >= b else math.nan
    row["h_max_150"] = float(np.interp(150.0, t, d["h_max"])) if t[-1] >= 150 else math.nan
    return row


def richardson(rows: list[dict], key: str) -> None:
    """Observed order and extrapolation (verification.richardson) from each run and the two
    before it, where the three sizes halve."""
    for i, r in enumerate(rows):
        r["order"] = r["V_extrapolated"] = math.nan
        if i < 2:
            continue
        trio = rows[i - 2: i + 1]
        try:
            p, v = verification.richardson([t["dx_min"] for t in trio], [t[key] for t in trio])
        except verification.VerificationError:  # not one refinement ratio
            continue
        if p > 0:  # nan (not monotone) or diverging: no extrapolation
            r["order"], r["V_extrapolated"] = p, v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from", dest="run_dir", help="summarize the runs DIR/dx* made before")
    ap.add_argument("--config", default=FIG3, help="a rectangle's configuration (default examples/fig3_adaptive.toml)")
    ap.add_argument("--dx-min", default="1,0.5,0.25", help="comma-separated finest sizes, coarse to fine")
    ap.add_argument("--t-end", type=float, default=500.0)
    ap.add_argument("--rtol", type=float, help="time.rtol and time.atol (default: 1e-2 for the example, else its own)")
    ap.add_argument("--as-shipped", action="store_true",
                    help="the example's own fine zones and time tolerances (default: one zone, rtol 1e-2, as the"
                         " convergence tables were made; another --config always runs with its own)")
    ap.add_argument("--key", default="V_100_150", help="the speed whose order is estimated (default V_100_150)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="a config override for every run, e.g. scheme.mass_h=consistent (repeatable)")
    ap.add_argument("--out", default="planar_front")
    args = ap.parse_args(argv)
    if args.run_dir is None:
        try:
            sizes = [float(s) for s in args.dx_min.split(",")]
        except ValueError:
            ap.error(f"--dx-min {args.dx_min!r}: not a comma-separated list of numbers")
        if os.path.exists(args.out) and os.listdir(args.out):
            ap.error(f"--out {args.out} is not empty; choose another directory")
        # the example's tables' settings; another config (--config) is run with its own
        pinned = not args.as_shipped and os.path.abspath(args.config) == os.path.abspath(FIG3)
        sets = STRIP + (ONE_ZONE if pinned else []) + [f"time.t_end={args.t_end}",
                                                       f"output.interval={args.t_end}"] + args.set
        if args.rtol:
            sets += [f"time.rtol={args.rtol}", f"time.atol={args.rtol}"]
        try:  # every configuration is checked before the first run
            cfgs = [config.load(args.config, sets + [f"adapt.dx_min={s}"]) for s in sizes]
        except InputError as exc:
            ap.error(f"{exc}")
        if cfgs[0].mesh.kind != "rectangle":
            ap.error(f"--config {args.config}: mesh.kind = {cfgs[0].mesh.kind!r}; the strip needs a rectangle")
        for s, cfg in zip(sizes, cfgs):
            Simulation(cfg).run(os.path.join(args.out, f"dx{s:g}"))
        args.run_dir = args.out
    if not os.path.isdir(args.run_dir):
        ap.error(f"--from {args.run_dir}: not a directory")
    dirs = sorted((os.path.join(args.run_dir, n) for n in os.listdir(args.run_dir) if n.startswith("dx")),
                  key=lambda p: -float(os.path.basename(p)[2:]))
    if not dirs:
        ap.error(f"--from {args.run_dir}: no run directories dx* in it")
    rows = [summarize(p) for p in dirs]
    if args.key not in rows[0]:
        ap.error(f"--key {args.key}: not one of " + ", ".join(k for k in rows[0] if k.startswith("V_")))
    richardson(rows, args.key)
    print(" ".join(f"{k:>14}" for k in rows[0]))
    for row in rows:
        print(" ".join(f"{v:>14.6g}" if isinstance(v, float) else f"{v:>14}" for v in row.values()))


if __name__ == "__main__":
    sys.exit(main())
