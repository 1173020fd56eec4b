"""How local is an adaptation? A part of the base mesh refined alone against the whole.

    python benchmarks/adapt_halo.py RUN_DIR [--time T] [--blocks 4x3] [--halo 0,1,2,3]

A distributed adaptive mesh would have each rank refine its own base cells (plus a halo of k
layers of neighbouring base cells) without seeing the rest. That gives the whole mesh's elements
in the rank's cells only if the red-green-blue closure (split an element's longest edge when any
of its edges is split) never carries a split farther than the halo. This measures it on a run's
frame (say Fig. 3 at t = 300): the marked elements of the frame at T set the size field
(``Adapter.target``); the whole base is refined to it, then each of the blocks x blocks
rectangles of base cells with k halo layers is refined alone; per k, the elements inside the
blocks that differ from the whole's (as sets of (centroid, area)). Seams are not crossed in either
(``refined_to(across=False)``), so that the two refinements differ by the halo only.
"""
import argparse
import os

import numpy as np
import scipy.sparse as sp

from fem_avalanche.config import loader
from fem_avalanche.meshing.adapt import FLUIDIZED, Adapter, base_domain, element_gradients
from fem_avalanche.meshing.meshtri import MeshTri
from fem_avalanche.runner.output import read_frame, read_series


def marked_centroids(m, s) -> np.ndarray:
    """The centroids of the frame's elements that the [adapt] criteria mark (``Adapter.marks``)."""
    p, t = m.points[:, :2].T, m.cells_dict["triangle"].T
    h, A = m.point_data["h"], m.point_data["A"]
    a_el = A[t].max(0)
    mark = a_el > s.A_above if s.A_above > 0 else np.zeros(t.shape[1], bool)
    e = np.flatnonzero(a_el > FLUIDIZED)
    for limit, f in ((s.grad_h, h), (s.grad_A, A)):
        if limit > 0 and len(e):
            mark[e[element_gradients(p, t[:, e], f) > limit]] = True
    return p[:, t[:, mark]].mean(1)


def signature(mesh: MeshTri, keep: np.ndarray) -> set:
    c = mesh.p[:, mesh.t[:, keep]].mean(1)
    u = mesh.p[:, mesh.t[1, keep]] - mesh.p[:, mesh.t[0, keep]]
    v = mesh.p[:, mesh.t[2, keep]] - mesh.p[:, mesh.t[0, keep]]
    a = np.abs(u[0] * v[1] - u[1] * v[0])
    return set(zip(np.round(c[0], 6), np.round(c[1], 6), np.round(a, 6)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--time", type=float, default=None, help="the frame nearest this t (default: the last)")
    ap.add_argument("--blocks", default="4x3", help="the base cut into NX x NY rectangles of cells")
    ap.add_argument("--halo", default="0,1,2,3", help="halo layers of base cells to try")
    args = ap.parse_args(argv)
    cfg = loader.load(os.path.join(args.run, "config.toml"))
    entries = read_series(args.run)
    t, path = entries[-1] if args.time is None else min(entries, key=lambda e: abs(e[0] - args.time))
    frame = read_frame(path)
    base = base_domain(cfg.mesh, cfg.adapt)
    adapter = Adapter(base, cfg.adapt)
    core = marked_centroids(frame, cfg.adapt)  # the finest zone's (a body zone is not drawn here)
    tree = adapter.zones_of(np.vstack([core, np.full(core.shape[1], adapter.dx_fine)]))
    bp, bt = base.mesh.p, base.mesh.t
    whole = adapter.refined_to(MeshTri(bp, bt), tree, across=False)
    nx, ny = (int(v) for v in args.blocks.split("x"))
    x0, x1, y0, y1 = base.bbox
    bc = bp[:, bt].mean(1)
    block = (np.minimum((bc[0] - x0) / (x1 - x0) * nx, nx - 1).astype(int) * ny
             + np.minimum((bc[1] - y0) / (y1 - y0) * ny, ny - 1).astype(int))
    # base cells sharing a vertex: one halo layer per product with this adjacency
    cv = sp.csr_matrix((np.ones(bt.size), (np.repeat(np.arange(bt.shape[1]), 3), bt.T.ravel())),
                       shape=(bt.shape[1], bp.shape[1]))
    adjacent = (cv @ cv.T).tocsr()
    wc = whole.p[:, whole.t].mean(1)
    w_block = (np.minimum((wc[0] - x0) / (x1 - x0) * nx, nx - 1).astype(int) * ny
               + np.minimum((wc[1] - y0) / (y1 - y0) * ny, ny - 1).astype(int))
    print(f"{args.run}, t = {t:g}: {core.shape[1]} marked elements, base {bt.shape[1]} cells, whole"
          f" {whole.t.shape[1]} elements; {nx * ny} blocks")
    print("| halo (base cells) | blocks that differ | elements that differ (largest block) | halo elements refined |")
    print("|---|---|---|---|")
    for k in (int(v) for v in args.halo.split(",")):
        differ, worst, extra = 0, 0, 0
        for b in range(nx * ny):
            own = block == b
            cells = own.copy()
            for _ in range(k):
                cells = cells | (adjacent @ cells.astype(float) > 0)
            part = adapter.refined_to(MeshTri(bp, np.ascontiguousarray(bt[:, cells])), tree, across=False)
            pc = part.p[:, part.t].mean(1)
            p_block = (np.minimum((pc[0] - x0) / (x1 - x0) * nx, nx - 1).astype(int) * ny
                       + np.minimum((pc[1] - y0) / (y1 - y0) * ny, ny - 1).astype(int))
            mine, ref = signature(part, p_block == b), signature(whole, w_block == b)
            d = len(mine ^ ref)
            differ += d > 0
            worst = max(worst, d)
            extra += int(np.sum(p_block != b))
        print(f"| {k} | {differ} of {nx * ny} | {worst} | {extra} |")


if __name__ == "__main__":
    main()
