"""A run's steps on a distributed mesh, for tests/test_distributed.py (under mpirun, or alone).

    python tests/distributed_step.py CONFIG.toml OUT.npz

Rank 0 builds the whole mesh and the initial state, ``distribute`` hands out the pieces, and every
rank steps its own to the config's t_end. The test compares what rank 0 writes to OUT.npz: the
state in the whole mesh's dof numbering (gathered here, for the comparison only), the step sizes
and the total mass after every step.
"""
import sys

import numpy as np

from fem_avalanche import config as config_mod
from fem_avalanche.config import fields as fields_mod
from fem_avalanche.meshing import domain as mesh_mod
from fem_avalanche.runner.simulation import initial_fields
from fem_avalanche.solver.assembly import P1System
from fem_avalanche.solver.distributed import distribute
from fem_avalanche.solver.petsc import PETScLinearSolver, petsc
from fem_avalanche.solver.timestep import BDF2


def main(path, out):
    cfg = config_mod.load(path)
    comm = petsc().COMM_WORLD
    whole, values = None, {}
    if comm.getRank() == 0:
        whole = mesh_mod.from_settings(cfg.mesh)
        u0 = initial_fields(cfg.initial, whole)
        values = dict(fields_mod.evaluate(cfg.fields.expressions(), whole.dof_coords), h=u0[:whole.ndof],
                      A=u0[whole.ndof:])
    local, mine = distribute(whole, comm, values)
    del whole
    h, A = mine.pop("h"), mine.pop("A")
    system = P1System(local, cfg.parameters, cfg.scheme, fields=mine)
    stepper = BDF2(system, cfg.time, cfg.solver, u_dirichlet=(cfg.boundary.h_in or cfg.initial.h0, 0.0),
                   linear=PETScLinearSolver.from_options(cfg.solver))
    state = stepper.initial_state(np.concatenate([h, A]))
    dts, masses = [], [system.total_mass(state.u)]

    def record(s, report):
        dts.append(report.dt)
        masses.append(system.total_mass(s.u))

    state = stepper.advance(state, cfg.time.t_end, on_step=record)
    part = local.part
    k = part.owned
    pieces = part.mpi.gather((part.natural[:k], state.u[:system.n][:k], state.u[system.n:][:k]), root=0)
    if comm.getRank() == 0:
        n = part.total
        u = np.empty(2 * n)
        for natural, hp, Ap in pieces:
            u[natural], u[n + natural] = hp, Ap
        np.savez(out, u=u, dt=np.array(dts), mass=np.array(masses), steps=state.steps, t=state.t,
                 ranks=comm.getSize())


if __name__ == "__main__":
    main(*sys.argv[1:3])
