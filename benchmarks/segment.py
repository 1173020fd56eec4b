"""Wall time of a stretch of an adaptive (or any) run, continued from its checkpoint in a copy.

    python benchmarks/segment.py RUN_DIR --time 4 [--code PATH] [--scratch DIR]

Copies RUN_DIR (without its VTU frames) to a scratch directory, continues it for ``--time``
units of t with ``fem-avalanche``'s own run loop (steps, diagnostics, adaptations; no frames
written), and prints one JSON line: the wall time, steps, adaptations and mean nodes, and the
last row's x0_mean and h_max, so that two versions of the code can be checked to compute the
same run. ``--code PATH``: import fem_avalanche from PATH (a ``git worktree`` of another
commit) instead of the installed one. Compare versions in one session, alternating, as ratios
(a shared machine); NUMBA_NUM_THREADS sets the threads.
"""
import argparse
import json
import os
import shutil
import sys
import tempfile
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", help="a run directory with config.toml and checkpoint.npz")
    ap.add_argument("--time", type=float, default=4.0, help="units of t to run on")
    ap.add_argument("--code", help="a source tree whose fem_avalanche to import")
    ap.add_argument("--scratch", help="where to copy the run (default: a temporary directory)")
    args = ap.parse_args()
    if args.code:
        sys.path.insert(0, os.path.abspath(args.code))
    import numpy as np

    import fem_avalanche
    from fem_avalanche.config import loader as config
    from fem_avalanche.runner import checkpoint
    from fem_avalanche.runner.simulation import Simulation

    scratch = args.scratch or tempfile.mkdtemp(prefix="segment_")
    out = os.path.join(scratch, "run")
    if os.path.exists(out):
        shutil.rmtree(out)
    shutil.copytree(args.run, out, ignore=shutil.ignore_patterns("*.vtu"))
    ck = checkpoint.read(out)
    for name in ck["entry_file"]:  # the restart checks that the frames it lists exist
        open(os.path.join(out, str(name)), "w").close()
    t0 = float(ck["times"][-1])
    cfg = config.load(os.path.join(out, "config.toml"),
                      overrides=[f"time.t_end={t0 + args.time}", "output.interval=1e9"])
    wall = time.perf_counter()
    Simulation(cfg).run(out, restart=True)
    wall = time.perf_counter() - wall
    d = np.genfromtxt(os.path.join(out, "diagnostics.csv"), delimiter=",", names=True)
    d = d[d["t"] > t0 * (1 + 1e-12)]
    adapted = 0
    if os.path.exists(os.path.join(out, "adaptations.csv")):
        a = np.genfromtxt(os.path.join(out, "adaptations.csv"), delimiter=",", names=True, ndmin=1)
        adapted = int(np.sum(a["t"] > t0 * (1 + 1e-12))) if a.size else 0
    print(json.dumps(dict(code=os.path.dirname(fem_avalanche.__file__), t=[t0, float(d["t"][-1])],
                          wall=round(wall, 2), steps=len(d), adaptations=adapted, nodes=int(d["nodes"].mean()),
                          x0_mean=float(d["x0_mean"][-1]), h_max=float(d["h_max"][-1]))))
    if not args.scratch:
        shutil.rmtree(scratch)


if __name__ == "__main__":
    main()
