"""One run on 1 and 2 MPI ranks: time per part and per rank, and what the ranks exchange.

    mpirun -n N python benchmarks/scaling.py distributed [--nodes 800000]
    mpirun -n N python benchmarks/scaling.py step [--nodes 800000] [--backend petsc|scipy]
    mpirun -n N python benchmarks/scaling.py segment --run DIR [--span 1]

* ``distributed``: the fluidized periodic 200 x 200 square of benchmarks/step.py (and of the
  peers' benchmarks, ../shared/peers) on a distributed mesh: rank 0 builds the whole mesh and
  hands out the pieces, then one backward-Euler step of dt = 0.1, Newton from the old state to
  ||R|| < 1e-8 ||R_0||. Per rank: its nodes (owned, ghosts), its peak memory, the seconds of the
  parts, and the values it receives per step (the ghost exchanges of the state and the Krylov
  products with J).
* ``step``: the same step on the replicated design (every rank holds and assembles the whole
  mesh; PETSc solves on its rows), for comparison.
* ``segment``: a stretch of a saved run (say Fig. 3 at dx_min = 0.5 or 0.25): DIR is linked
  (hard links, nothing is copied or changed) into a scratch directory and restarted there for
  ``span`` units of t; an adaptive run's mesh is distributed by base cells (each rank its pieces),
  and per rank its owned and ghost nodes and peak memory are printed too.

Rank 0 prints, for every rank, the wall seconds of the parts: the residual and Jacobian assembly
(every rank assembles the whole, replicated mesh), copying its rows into PETSc, the
preconditioner's set-up, the Krylov iterations, gathering the solution, the adaptations (segment),
and the whole; and the communication: the unknowns of other ranks that a product with J
receives (ghosts), and the solution's all-gather per solve.
"""
import argparse
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np
import step  # benchmarks/step.py

import fem_avalanche as fa
from fem_avalanche import ranks
from fem_avalanche.solver import petsc as petsc_mod
from fem_avalanche.solver.assembly import P1System

ASSEMBLY = [0.0]
_evaluate = P1System.evaluate


def _timed_evaluate(self, u, jacobian=True):
    t = time.perf_counter()
    try:
        return _evaluate(self, u, jacobian)
    finally:
        ASSEMBLY[0] += time.perf_counter() - t


P1System.evaluate = _timed_evaluate  # this benchmark's clock on the assembly; nothing else changes


def fluidized_step(nodes: int, backend: str) -> dict:
    opts = fa.SolverOptions(linear="amg", newton_tol=1e-6, backend=backend)
    dom, _, stepper, u0 = step.fluidized(nodes, opts)  # benchmarks/step.py's state
    state = stepper.initial_state(u0)
    a0, hist = stepper.history(state, 0.1)
    r0 = np.linalg.norm(stepper.residual(u0, hist, a0, 0.1, jacobian=False)[0])
    ASSEMBLY[0] = 0.0
    t = time.perf_counter()
    u, rep = stepper.solve_step(state, 0.1)
    seconds = time.perf_counter() - t
    r = np.linalg.norm(stepper.residual(u, hist, a0, 0.1, jacobian=False)[0])
    import resource
    out = dict(nodes=dom.ndof, newton=rep.newton, krylov=rep.krylov, rel_residual=float(r / r0), total=seconds,
               peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    if hasattr(stepper.linear, "ghosts"):
        out["ghosts"] = stepper.linear.ghosts
    return out


def distributed_step(nodes: int, petsc_options: str = "") -> dict:
    import resource

    from fem_avalanche.solver.distributed import distribute

    whole, fields, clock = None, {}, time.perf_counter()
    peak_start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # the interpreter and libraries
    if ranks.is_root():
        whole, u0 = step.fluidized_square(nodes)
        fields = {"h": u0[: whole.ndof], "A": u0[whole.ndof:]}
    local, values, _ = distribute(whole, fields=fields)
    del whole, fields
    distributing = time.perf_counter() - clock
    peak_distributed = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    opts = fa.SolverOptions(linear="amg", newton_tol=1e-6, backend="petsc", petsc_options=petsc_options)
    system = P1System(local, step.PARAMS)
    stepper = fa.solver.BDF2(system, fa.TimeOptions(dt_init=0.1), opts)
    u0 = np.concatenate([values["h"], values["A"]])
    state = stepper.initial_state(u0)
    a0, hist = stepper.history(state, 0.1)
    V = system.space
    r0 = V.norm(V.own(stepper.residual(u0, hist, a0, 0.1, jacobian=False)[0]))
    ASSEMBLY[0] = 0.0
    layout = local.part.layout
    exchanges = layout.exchanges
    t = time.perf_counter()
    u, rep = stepper.solve_step(state, 0.1)
    seconds = time.perf_counter() - t
    r = V.norm(V.own(stepper.residual(u, hist, a0, 0.1, jacobian=False)[0]))
    ghosts = stepper.linear.ghosts  # off-rank columns of this rank's rows of J
    received = (layout.exchanges - exchanges) * layout.exchanged() + rep.krylov * ghosts
    return dict(nodes=local.part.total, owned=local.part.owned, ghost_nodes=local.part.n - local.part.owned,
                newton=rep.newton, krylov=rep.krylov, rel_residual=float(r / r0), total=seconds,
                distribute=distributing, ghosts=ghosts, received_mb=received * 8 / 1e6, peak_start_mb=peak_start,
                peak_distributed_mb=peak_distributed,
                peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


def segment(run: str, span: float) -> dict:
    from fem_avalanche.config import loader

    scratch = os.path.join(tempfile.gettempdir(), f"fa-scaling-{os.getpid() if ranks.is_root() else 0}")
    c = ranks.comm()
    if c is not None:
        scratch = c.bcast(scratch)
    if ranks.is_root():
        shutil.copytree(run, scratch, copy_function=os.link)
        for name in ("diagnostics.csv", "adaptations.csv", "fields.pvd", "config.toml", "checkpoint.npz", "front.npz"):
            if os.path.exists(os.path.join(scratch, name)):  # written again: a copy, not the run's own file
                os.unlink(os.path.join(scratch, name))
                shutil.copy2(os.path.join(run, name), os.path.join(scratch, name))
    ranks.barrier()
    try:
        t0 = float(np.load(os.path.join(scratch, "checkpoint.npz"))["times"][-1])
        cfg = loader.load(os.path.join(scratch, "config.toml"), {"time.t_end": t0 + span, "output.interval": span})
        ASSEMBLY[0] = 0.0
        sim = fa.Simulation(cfg)
        t = time.perf_counter()
        summary = sim.run(scratch, restart=True)
        seconds = time.perf_counter() - t
        adapt = 0.0
        if ranks.is_root() and os.path.exists(os.path.join(scratch, "adaptations.csv")):
            import csv
            with open(os.path.join(scratch, "adaptations.csv")) as f:
                adapt = sum(float(r["seconds"]) for r in csv.DictReader(f) if float(r["t"]) > t0)
        import resource
        out = dict(t0=t0, span=span, steps=summary.steps - int(np.load(os.path.join(run, "checkpoint.npz"))["steps"]),
                   nodes=sim.domain.nodes, total=seconds, adaptation=adapt,
                   peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
        part = getattr(sim.domain, "part", None)
        if part is not None:  # a distributed mesh: this rank's share of it
            out.update(owned=part.owned, ghost_nodes=part.n - part.owned)
        if hasattr(sim.stepper.linear, "ghosts"):
            out["ghosts"] = sim.stepper.linear.ghosts
        return out
    finally:
        ranks.barrier()
        if ranks.is_root():
            shutil.rmtree(scratch, ignore_errors=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=("distributed", "step", "segment"))
    ap.add_argument("--nodes", type=int, default=800_000)
    ap.add_argument("--backend", default="auto", choices=("auto", "petsc", "scipy"))
    ap.add_argument("--run", help="segment: the run directory to continue (left unchanged)")
    ap.add_argument("--span", type=float, default=1.0)
    ap.add_argument("--petsc-options", default="", help="distributed: solver.petsc_options (PETSc's form)")
    ap.add_argument("--json", help="append the result (rank 0) to this JSON-lines file")
    args = ap.parse_args()
    if args.what == "segment" and not (args.run and os.path.isfile(os.path.join(args.run, "checkpoint.npz"))):
        sys.exit("error: segment needs --run DIR with a checkpoint.npz")
    if args.what == "distributed":
        result = distributed_step(args.nodes, args.petsc_options)
    else:
        result = fluidized_step(args.nodes, args.backend) if args.what == "step" else segment(args.run, args.span)
        if args.what == "step":  # the replicated mesh: every rank receives the whole solution
            result["allgather_mb_per_solve"] = 2 * result["nodes"] * 8 / 1e6
    result.update(ranks=ranks.size(), assembly=ASSEMBLY[0], **{k: v for k, v in petsc_mod.SECONDS.items()})
    c = ranks.comm()
    every = c.gather(result) if c is not None else [result]
    if not ranks.is_root():
        return
    keys = ["total", "assembly", "copy", "pc_setup", "ksp_solve", "gather", "layout"] + \
        (["adaptation", "peak_mb"] if args.what == "segment" else []) + \
        (["distribute", "peak_start_mb", "peak_distributed_mb", "peak_mb", "received_mb"]
         if args.what == "distributed" else []) + \
        (["peak_mb"] if args.what == "step" else [])
    per_rank = ("ghosts", "owned", "ghost_nodes")
    head = {k: v for k, v in result.items() if k not in keys and k not in per_rank}
    print(f"{args.what}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in head.items()))
    print("rank " + " ".join(f"{k:>11}" for k in keys + list(per_rank)))
    for r, res in enumerate(every):
        print(f"{r:>4} " + " ".join(f"{res.get(k, 0.0):>11.3f}" for k in keys)
              + " ".join(f"{res.get(k, 0):>11}" for k in per_rank))
    if args.json:
        with open(args.json, "a") as f:
            f.write(json.dumps(dict(what=args.what, per_rank=every)) + "\n")


if __name__ == "__main__":
    main()
