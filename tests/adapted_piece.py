"""A distributed adapted mesh, for tests/test_forest.py (under mpirun, or alone).

    python tests/adapted_piece.py CONFIG.toml OUT.npz STEPS

Every rank makes the serial adapted mesh of the config's initial state (``Adapter.adapted``, three
times, as a run starts) and its own piece of the same mesh (``adapted_piece``, its base cells by
PT-Scotch). Rank 0 writes to OUT.npz what the test compares: the whole mesh's cells and dofs (as
coordinate keys) in the serial mesh and in the pieces' natural order, the largest difference of
the residual F(u) and of J v at the owned dofs from the serial mesh's, and the state after STEPS
steps on the pieces (PETSc's solves), in the natural order, with the mass after each step.
"""
import sys

import numpy as np

from fem_avalanche import config as config_mod
from fem_avalanche.meshing.adapt import Adapter, base_domain
from fem_avalanche.meshing.forest import Forest, centroid_key, seam_key
from fem_avalanche.solver.adapted import adapted_piece, partition
from fem_avalanche.solver.assembly import P1System
from fem_avalanche.solver.petsc import PETScLinearSolver, petsc
from fem_avalanche.solver.timestep import BDF2


def gathered(mpi, natural, values):
    """values (of the owned items, numbered ``natural``) in the whole mesh's order, on rank 0."""
    parts = mpi.gather((natural, values), root=0)
    if parts is None:
        return None
    n = sum(len(k) for k, _ in parts)
    out = np.empty(n, dtype=parts[0][1].dtype)
    for k, v in parts:
        out[k] = v
    return out


def main(path, out, steps):
    cfg = config_mod.load(path)
    comm = petsc().COMM_WORLD
    mpi = comm.tompi4py()
    adapter = Adapter(base_domain(cfg.mesh, cfg.adapt), cfg.adapt)
    serial = adapter.base
    for _ in range(3):
        serial = adapter.adapted(serial, cfg.initial(serial))
    tree = adapter.zones_of(adapter.core)
    forest = Forest(adapter)
    owner = partition(forest, forest.weights(tree), comm)
    piece = adapted_piece(forest, owner, tree, comm)
    part = piece.part
    k = part.owned
    # the residual and the Jacobian's action at the owned dofs, against the serial mesh's
    S, Sp = P1System(serial, cfg.parameters, cfg.scheme), P1System(piece, cfg.parameters, cfg.scheme)
    u, up = cfg.initial(serial), cfg.initial(piece)
    x0, x1, y0, y1 = serial.bbox

    def probe(d):  # the same at a dof's periodic images
        x, y = 2 * np.pi * (d.dof_coords[0] - x0) / (x1 - x0), 2 * np.pi * (d.dof_coords[1] - y0) / (y1 - y0)
        return np.concatenate([np.cos(x) + np.sin(2 * y), np.sin(x) * np.cos(y)])
    v, vp = probe(serial), probe(piece)
    F, J = S.evaluate(u)
    Fp, Jp = Sp.evaluate(up)
    Jv, Jpv = J.matvec(v), Jp.matvec(vp)
    skey = seam_key(serial.dof_coords, serial.bbox, serial.periodic)
    pkey = seam_key(piece.dof_coords[:, :k], piece.bbox, piece.periodic)
    order = np.argsort(skey)
    at = order[np.searchsorted(skey[order], pkey)]
    assert np.array_equal(skey[at], pkey), "an owned dof of the piece is not a dof of the serial mesh"
    n, m = serial.ndof, Sp.n
    both = np.concatenate([at, n + at])
    own = np.concatenate([np.arange(k), m + np.arange(k)])
    dF = part.max(np.abs(Fp[own] - F[both])) / np.abs(F).max()
    dJ = part.max(np.abs(Jpv[own] - Jv[both])) / np.abs(Jv).max()
    # steps on the pieces
    stepper = BDF2(Sp, cfg.time, cfg.solver, u_dirichlet=(cfg.initial.h0, 0.0),
                   linear=PETScLinearSolver.from_options(cfg.solver))
    state = stepper.initial_state(up)
    masses = [Sp.total_mass(state.u)]
    for _ in range(steps):
        state, _ = stepper.step(state, 0.1)
        masses.append(Sp.total_mass(state.u))
    cells = piece.cell_natural[part.cells]
    ckeys = gathered(mpi, cells, centroid_key(piece.mesh.p, piece.mesh.t[:, part.cells]))
    dkeys = gathered(mpi, part.natural[:k], pkey)
    h = gathered(mpi, part.natural[:k], state.u[:m][:k])
    A = gathered(mpi, part.natural[:k], state.u[m:][:k])
    held = mpi.gather(int(np.count_nonzero(part.cells)), root=0)
    if comm.getRank() == 0:
        np.savez(out, serial_cells=centroid_key(serial.mesh.p, serial.mesh.t), serial_dofs=skey, cells=ckeys,
                 dofs=dkeys, dF=dF, dJ=dJ, h=h, A=A, mass=np.array(masses), t=state.t, ranks=comm.getSize(),
                 owned_cells=np.array(held), total_cells=piece.cells, total_dofs=part.total)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
