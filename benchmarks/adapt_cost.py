"""Cost of the mesh adaptations of an adaptive run, from its checkpoint.

    python benchmarks/adapt_cost.py RUN_DIR [--adaptations 3] [--steps 20]

Restores RUN_DIR/checkpoint.npz (a run of ``fem-avalanche run`` with ``[adapt]``), takes
``--steps`` steps, then ``--adaptations`` times: one adaptation (``AdaptiveMesh.adapt``) and
``--steps`` more steps. Each row gives the seconds of the adaptation, how many meshes it made
(more than one where ``adapt.transfer_tol`` made it keep sizes), the nodes and the transfer
error, and the phases: making meshes (``Adapter.adapted``), building the system and stepper of
the mesh kept (``Simulation._build``), and the rest (transfer and its error). The last line is
a digest of the meshes and states, so that two versions of the code can be checked to make
the same ones. Compare versions in one session, alternating, as ratios (a shared machine).
"""
import argparse
import hashlib
import time

import numpy as np

from fem_avalanche.config import loader as config
from fem_avalanche.runner.simulation import Simulation


def timed(obj, name, log):
    """Wrap obj.name so that its calls add their seconds to log[name]."""
    f = getattr(obj, name)

    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            log[name] = log.get(name, 0.0) + time.perf_counter() - t
            log[name + "_calls"] = log.get(name + "_calls", 0) + 1

    setattr(obj, name, wrapper)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--adaptations", type=int, default=3)
    ap.add_argument("--steps", type=int, default=20)
    a = ap.parse_args()
    cfg = config.load(f"{a.run_dir}/config.toml", overrides=["time.t_end=1e5"])
    sim = Simulation(cfg)
    state = sim.restore(a.run_dir).state
    log = {}
    timed(sim.adapter, "adapted", log)
    timed(sim, "_build", log)
    mesh, disc = sim.adaptive_mesh(), sim.disc
    digest = hashlib.md5()
    for _ in range(a.steps):
        state, _ = disc.stepper.step(state, state.dt_next)
    print(f"{a.run_dir}: t = {state.t:.4f}, {sim.domain.mesh.p.shape[1]} nodes")
    print("adaptation  seconds  meshes  nodes    transfer_error  making  build  rest")
    total = 0.0
    for k in range(a.adaptations):
        log.clear()
        disc, state, done = mesh.adapt(disc, state)
        row = done.row()
        total += row["seconds"]
        rest = row["seconds"] - log["adapted"] - log["_build"]
        print(f"{k + 1:10d}  {row['seconds']:7.2f}  {log['adapted_calls']:6d}  {row['nodes']:7d}"
              f"  {row['transfer_error']:14.3f}  {log['adapted']:6.2f}  {log['_build']:5.2f}  {rest:4.2f}")
        digest.update(disc.domain.mesh.t.tobytes())
        digest.update(np.asarray(state.states).tobytes())
        for _ in range(a.steps):
            state, _ = disc.stepper.step(state, state.dt_next)
    print(f"total {total:.2f} s; digest of meshes and states {digest.hexdigest()}")


if __name__ == "__main__":
    main()
