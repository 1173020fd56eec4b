"""Nodes of the mesh one adaptation would make for a run's last state, by marking, buffer and
grading, against the uniform mesh at the same finest size (docs/adaptive.md, "How many nodes
the fingered front needs"). Only the adapter runs: no stepping.

    python benchmarks/adapt_nodes.py RUN_DIR [--dx-min 1 0.5 0.25] [--settings "front only,6,0.5" ...]

``--settings``: marking (default or front only), buffer, grading; by default the table's six.
The sizes the run keeps (``adapt.transfer_tol``), if its checkpoint has any, are kept here too.
"""
import argparse
import dataclasses

import numpy as np

from fem_avalanche.config import loader as config
from fem_avalanche.meshing.adapt import Adapter, base_domain
from fem_avalanche.runner import checkpoint

SETTINGS = [("default", 8.0, 0.5), ("default", 4.0, 0.5), ("default", 2.0, 1.0),
            ("front only", 8.0, 0.5), ("front only", 4.0, 0.5), ("front only", 2.0, 1.0)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="an adaptive run's directory (config.toml, checkpoint.npz)")
    ap.add_argument("--dx-min", type=float, nargs="+", default=[1.0, 0.5, 0.25])
    ap.add_argument("--settings", nargs="+", help="MARKING,BUFFER,GRADING each")
    args = ap.parse_args()
    settings = SETTINGS
    if args.settings:
        settings = [(m, float(b), float(g)) for m, b, g in (v.split(",") for v in args.settings)]
    cfg, ck = config.load(f"{args.run}/config.toml"), checkpoint.read(args.run)
    here = Adapter(base_domain(cfg.mesh, cfg.adapt), cfg.adapt)
    domain, u = here.domain_of(ck["mesh_p"], ck["mesh_t"]), np.asarray(ck["states"][-1])
    print(f"state at t = {float(ck['times'][-1]):g} on {domain.mesh.p.shape[1]} nodes")
    for dx_min in args.dx_min:
        for mark, buffer, grading in settings:
            s = dataclasses.replace(cfg.adapt, dx_min=dx_min, buffer=buffer, grading=grading,
                                    **(dict(grad_h=0.1, grad_A=0.05) if mark == "front only" else {}))
            ad = Adapter(base_domain(cfg.mesh, s), s)
            ad.keep = ck.get("adapt_keep", np.zeros((3, 0)))
            n = ad.adapted(domain, u).mesh.p.shape[1]
            uniform = cfg.mesh.Lx * cfg.mesh.Ly / ad.dx_fine**2
            print(f"dx_min {dx_min:g}  {mark:10s} buffer {buffer:g} grading {grading:g}: {n} nodes,"
                  f" {100 * n / uniform:.1f}% of the uniform {uniform:.0f}", flush=True)


if __name__ == "__main__":
    main()
