"""Make every picture of docs/gallery.md into docs/images/ (each checked to be under 300 KB).

    python docs/figures.py --run FIG3_RUN_DIR [--out docs/images]     # the committed pictures
    python docs/figures.py --quick --out DIR                           # coarse, in about a minute (the test)
    python docs/figures.py --only fig1,fig2 [--out DIR]                # some of them

FIG3_RUN_DIR is a run of examples/fig3_adaptive.toml to t = 500 (the committed pictures: its one-zone setting of
dx_min = 0.5 from its header, about half an hour on 2 MPI ranks; docs/timings.md).
Without --run (and with --quick) the Fig. 3 pictures come from a small run made here. The chute
picture is examples/runout.toml to t = 30, made here. ``main`` returns the figures' numbers.
"""
import argparse
import os
import sys
import tempfile

import numpy as np

import fem_avalanche as fa
from fem_avalanche.runner.output import read_frame, read_series
from fem_avalanche.viz.plots import _pyplot

HERE = os.path.dirname(os.path.abspath(__file__))
EXAMPLES = os.path.join(HERE, "..", "examples")
LIMIT = 300_000  # bytes per picture
NAMES = ("fig1", "fig2", "fig3", "chute", "adaptive_mesh")


def small_fig3(out: str) -> str:
    """The Fig. 3 set-up shrunk to 150 x 60 on an adaptive mesh, to t = 60: a stand-in run."""
    sets = ["mesh.Lx=150.0", "mesh.Ly=60.0", "time.t_end=60.0", "output.interval=10.0", "initial.x_center=30.0",
            "adapt.dx_min=1.0", "adapt.body_dx=0", "adapt.dx_max=4.0", "initial.noise=0.05", "scheme.mass_h=lumped",
            "scheme.mass_A=lumped", "scheme.reaction=nodal", "scheme.mobility=centroid"]
    fa.Simulation(fa.load_config(os.path.join(EXAMPLES, "fig3_adaptive.toml"), sets)).run(out)
    return out


def runout(out: str, t_end: float) -> str:
    fa.Simulation(fa.load_config(os.path.join(EXAMPLES, "runout.toml"), [f"time.t_end={t_end}",
                                                                          "output.interval=10.0"])).run(out)
    return out


def mesh_picture(run_dir: str, t: float, path: str, window: float = 60.0) -> str:
    """The adaptive mesh of the frame nearest t, cropped to a window around the front (the
    cells where A > 1e-3 lie), edges over h in grey."""
    entries = read_series(run_dir)
    _, frame = min(entries, key=lambda e: abs(e[0] - t))
    m = read_frame(frame)
    p, tri, h, A = m.points[:, :2], m.cells_dict["triangle"], m.point_data["h"], m.point_data["A"]
    front = float(p[A > 1e-3, 0].max()) if np.any(A > 1e-3) else float(p[:, 0].mean())
    x0, x1 = front - window, front + 0.5 * window
    y0 = float(p[:, 1].min())
    keep = np.all((p[tri, 0] > x0 - 5) & (p[tri, 0] < x1 + 5) & (p[tri, 1] < y0 + window + 5), axis=1)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.tripcolor(p[:, 0], p[:, 1], tri[keep], h, cmap="gray", shading="gouraud", rasterized=True)
    ax.triplot(p[:, 0], p[:, 1], tri[keep], color="#1f77b4", lw=0.25)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y0 + window)
    ax.set_aspect("equal")
    ax.set_xlabel("x (grains, downhill)")
    ax.set_ylabel("y (grains)")
    ax.set_title(f"the adaptive mesh at the front, t = {entries[[e[1] for e in entries].index(frame)][0]:g}")
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "images"))
    ap.add_argument("--run", help="a run of examples/fig3_adaptive.toml (default: a small one made here)")
    ap.add_argument("--times", default="170,300,500", help="with --run: the Fig. 3 panels' times")
    ap.add_argument("--quick", action="store_true", help="coarse figures, small runs (about a minute)")
    ap.add_argument("--only", default=",".join(NAMES),
                    help=f"comma-separated pictures (default all: {','.join(NAMES)})")
    args = ap.parse_args(argv)
    only = args.only.split(",")
    if set(only) - set(NAMES):
        ap.error(f"--only: unknown picture {sorted(set(only) - set(NAMES))[0]!r}; known: {', '.join(NAMES)}")
    os.makedirs(args.out, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="gallery-") as work:  # its runs: made, drawn, gone
        return _draw(args, only, work)


def _draw(args, only, work) -> dict:
    run = None
    if {"fig3", "adaptive_mesh"} & set(only):
        run = args.run or small_fig3(os.path.join(work, "fig3"))
    times = [float(t) for t in args.times.split(",")] if args.run else [20.0, 40.0, 60.0]
    made = {}
    for name in ("fig1", "fig2"):
        if name in only:
            made[name] = fa.figure(name, os.path.join(args.out, f"{name}.png"), quick=args.quick, overwrite=True)
    if "fig3" in only:
        made["fig3"] = fa.figure("fig3", os.path.join(args.out, "fig3.png"), run=run, times=times, overwrite=True)
    if "chute" in only:
        chute = runout(os.path.join(work, "runout"), 20.0 if args.quick else 30.0)
        made["chute"] = fa.figure("fig3", os.path.join(args.out, "chute.png"), run=chute,
                                  times=[10.0, 20.0] if args.quick else [10.0, 30.0], overwrite=True)
    if "adaptive_mesh" in only:
        mesh_picture(run, times[1], os.path.join(args.out, "adaptive_mesh.png"))
    for name in only:
        size = os.path.getsize(os.path.join(args.out, f"{name}.png"))
        print(f"{name}.png: {size / 1000:.0f} KB")
        if size > LIMIT:
            sys.exit(f"{name}.png is {size} bytes, over the {LIMIT} of a docs picture")
    return {k: v.numbers for k, v in made.items()}


if __name__ == "__main__":
    main()
