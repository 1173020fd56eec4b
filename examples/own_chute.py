"""Your own chute, from outline to run: a funnel with a diamond-shaped obstacle, meshed with gmsh's
Python API, then run and drawn.

    python examples/own_chute.py --out runs/own              # size 1.0, to t = 40 (~1 min)
    python examples/own_chute.py --out runs/own --short      # coarse, to t = 2 (the test's mode)

What a mesh file needs, for any outline of your own (docs/chutes.md):
* **Downhill is +x.** The model's x is the downhill direction (the drift of h and h_x in delta):
  draw the chute with its inflow at the smallest x and its outflow at the largest.
* **Physical names** on the boundary lines: ``inflow`` (h is held at ``boundary.h_in``, A = 0),
  ``outflow`` (material leaves freely), ``wall`` (no flux: the banks, and the edges of every
  obstacle, which is a hole in the surface). Every boundary line carries one of the three; the
  surface is one physical group (any name).
* **The file**: gmsh's .msh (format 4.1 here; 2.2 reads too), triangles, in the plane z = 0.

It writes DIR/own_chute.msh and DIR/own_chute.toml (``mesh.kind = "file"``, relative to the
config), runs that config into DIR/run (open DIR/run/fields.pvd in ParaView, or
``pvpython examples/paraview_run.py DIR/run OUT.png``) and draws h at three times there.
"""
import argparse
import os
import sys

import gmsh

import fem_avalanche as fa
from fem_avalanche.cli import main as cli

# the outline, counter-clockwise: a funnel from 40 wide at the inflow (x = 0) to 24 wide from x = 70
OUTLINE = [(0.0, 0.0), (40.0, 0.0), (70.0, 8.0), (120.0, 8.0), (120.0, 32.0), (70.0, 32.0), (40.0, 40.0),
           (0.0, 40.0)]
OBSTACLE = [(80.0, 20.0), (86.0, 16.0), (92.0, 20.0), (86.0, 24.0)]  # a diamond, its tip uphill

CONFIG = """# your own chute (examples/own_chute.py wrote this)
[mesh]
kind = "file"
file = "own_chute.msh"

[initial]
x_center = 15.0   # a fluidized stripe across the funnel's mouth
width = 10.0

[time]
t_end = {t_end}
rtol = 1e-2
atol = 1e-2

[output]
interval = {interval}

[scheme]
# cells of about {size} at the front: the lumped scheme (the default rules want 0.5 or finer there)
mass_h = "lumped"
mass_A = "lumped"
reaction = "nodal"
mobility = "centroid"
"""


def mesh_chute(path: str, size: float) -> None:
    """OUTLINE with OBSTACLE as a hole, meshed at ``size``, into ``path``, with the physical names
    the solver reads: the line at x = 0 ``inflow``, the one at the largest x ``outflow``, every
    other line (banks and the obstacle's edges) ``wall``."""
    gmsh.initialize(["-noenv"])
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("own_chute")
        g = gmsh.model.geo
        x_in, x_out = min(x for x, _ in OUTLINE), max(x for x, _ in OUTLINE)
        pts = [g.addPoint(x, y, 0.0) for x, y in OUTLINE]
        lines = [g.addLine(pts[i], pts[(i + 1) % len(pts)]) for i in range(len(pts))]
        ends = list(zip(OUTLINE, OUTLINE[1:] + OUTLINE[:1]))
        inflow = [ln for ((xa, _), (xb, _)), ln in zip(ends, lines) if xa == xb == x_in]
        outflow = [ln for ((xa, _), (xb, _)), ln in zip(ends, lines) if xa == xb == x_out]
        banks = [ln for ln in lines if ln not in inflow + outflow]
        q = [g.addPoint(x, y, 0.0) for x, y in OBSTACLE]
        hole = [g.addLine(q[i], q[(i + 1) % len(q)]) for i in range(len(q))]
        surface = g.addPlaneSurface([g.addCurveLoop(lines), g.addCurveLoop(hole)])
        g.synchronize()
        for name, curves in (("inflow", inflow), ("outflow", outflow), ("wall", banks + hole)):
            gmsh.model.setPhysicalName(1, gmsh.model.addPhysicalGroup(1, curves), name)
        gmsh.model.setPhysicalName(2, gmsh.model.addPhysicalGroup(2, [surface]), "domain")
        gmsh.option.setNumber("Mesh.MeshSizeMin", size)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.model.mesh.generate(2)
        gmsh.option.setNumber("Mesh.MshFileVersion", 4.1)
        gmsh.write(path)
    finally:
        gmsh.finalize()


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="a new directory: the mesh, the config and DIR/run")
    ap.add_argument("--size", type=float, default=1.0, help="the element size (default 1)")
    ap.add_argument("--short", action="store_true", help="size 2, to t = 2 (the test's mode)")
    args = ap.parse_args(argv)
    size, t_end, interval = (2.0, 2.0, 1.0) if args.short else (args.size, 40.0, 4.0)
    if os.path.exists(args.out):
        sys.exit(f"error: --out {args.out} exists; give a new directory")
    os.makedirs(args.out)
    msh, toml = os.path.join(args.out, "own_chute.msh"), os.path.join(args.out, "own_chute.toml")
    mesh_chute(msh, size)
    dom = fa.meshing.load_mesh(msh)  # read back as the run will: its tags and triangles
    print(dom.describe())
    with open(toml, "w") as f:
        f.write(CONFIG.format(t_end=t_end, interval=interval, size=size))
    run = os.path.join(args.out, "run")
    if cli(["run", toml, "--out", run]) != 0:
        sys.exit(1)
    times = "0,1,2" if args.short else "0,20,40"
    cli(["render", run, "--times", times])
    return dict(boundaries={k: len(v) for k, v in dom.boundaries.items()}, nodes=dom.mesh.p.shape[1], run=run)


if __name__ == "__main__":
    main()
