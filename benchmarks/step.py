"""Cost of one implicit step: fast path against the plain scikit-fem route, on two states.

    python benchmarks/step.py [--state stripe|fluidized|both] [--nodes 50000 200000 800000]
                              [--plain-max 250000] [--plain-solve-max 250000]

* ``stripe``: a structured periodic rectangle (dx = 1), a narrow fluidized stripe with 1% noise
  on a static deposit, beta = -2 (the project's first benchmark): seconds per residual+Jacobian
  (fast, and plain ``skfem.asm`` of the forms), per AMG-GMRES solve, per Newton iteration.
* ``fluidized``: issue 15's problem, a periodic 200 x 200 square of n x n cells (right
  triangles), alpha 0.14, phi 0.5, delta0 1.16, beta +2, h = 2.285 + 3 exp(-((x-100)/15)^2)
  (1 + 0.05 cos(2 pi y/200)), A = exp(-((x-100)/20)^2): fluidized nearly everywhere. One
  backward-Euler step of dt = 0.1 from that state, Newton from the old state. The plain route
  is ``reference_evaluate`` (skfem.asm) every iteration plus GMRES preconditioned by pyamg's
  smoothed aggregation on the whole Jacobian, to the same relative residual; both are timed in
  the same process, so their ratio is meaningful on a shared machine.

Every row reports the final relative residual ||R|| / ||R_0|| of the step, and the peak memory.
"""
import argparse
import resource
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import fem_avalanche as fa
from fem_avalanche.solver.reference import reference_evaluate


def best_of(f, repeat=3):
    out, best = None, np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def peak_gb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20


def stripe(n):
    ny = int(np.sqrt(n / 1.25))
    nx = int(round(n / ny))
    cfg = fa.Config().updated(mesh=dict(Lx=float(nx), Ly=float(ny), dx=1.0),
                              initial=dict(x_center=nx / 4.0, noise=0.01), solver=dict(linear="amg"))
    sim = fa.Simulation(cfg)
    return sim.domain, sim.params, sim.stepper, sim.u0


PARAMS = fa.Parameters(alpha=0.14, phi=0.5, delta0=1.16, beta=2.0)


def fluidized_square(n):
    """The periodic 200 x 200 square of about n nodes and the fluidized state on it (u = h, A)."""
    cells = int(round(np.sqrt(n)))
    dom = fa.meshing.rectangle(200.0, 200.0, 200.0 / cells)
    x, y = dom.dof_coords
    h = 2.285 + 3.0 * np.exp(-((x - 100.0) / 15.0) ** 2) * (1.0 + 0.05 * np.cos(2 * np.pi * y / 200.0))
    A = np.exp(-((x - 100.0) / 20.0) ** 2)
    return dom, np.concatenate([h, A])


def fluidized(n, solver=None):
    dom, u0 = fluidized_square(n)
    params = PARAMS
    solver = solver or fa.SolverOptions(linear="amg", newton_tol=1e-6)  # reaches |R| / |R0| < 1e-8
    # under mpirun (benchmarks/scaling.py step) every rank assembles the whole: the replicated design
    system = fa.solver.P1System(dom, params)
    return dom, params, fa.solver.BDF2(system, fa.TimeOptions(dt_init=0.1), solver), u0


def plain_step(dom, params, stepper, u_old, dt, rtol):
    """Backward Euler by the plain route: skfem.asm every iteration, GMRES + SA on the whole J."""
    import pyamg

    M = stepper.M
    u, r0, its, krylov = u_old.copy(), None, 0, 0
    while True:
        F, B = reference_evaluate(dom, params, u)
        R = M * (u - u_old) / dt + F
        r = np.linalg.norm(R)
        r0 = r if r0 is None else r0
        if r <= rtol * r0 or its >= 12:
            return its, krylov, r / r0
        J = B.full() + sp.diags(M / dt)
        ml = pyamg.smoothed_aggregation_solver(J.tocsr())
        count = [0]
        du, _ = spla.gmres(J, -R, M=ml.aspreconditioner(), rtol=1e-2 * rtol, atol=0.0, restart=80, maxiter=10,
                           callback=lambda _: count.__setitem__(0, count[0] + 1), callback_type="pr_norm")
        u, its, krylov = u + du, its + 1, krylov + count[0]


def fast_step(stepper, u0, dt):
    state = stepper.initial_state(u0)
    a0, hist = stepper.history(state, dt)
    r0 = np.linalg.norm(stepper.residual(u0, hist, a0, dt, jacobian=False)[0])
    t = time.perf_counter()
    u, rep = stepper.solve_step(state, dt)
    seconds = time.perf_counter() - t
    r = np.linalg.norm(stepper.residual(u, hist, a0, dt, jacobian=False)[0])
    return seconds, rep, r / r0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--state", choices=("stripe", "fluidized", "both"), default="both")
    ap.add_argument("--nodes", type=int, nargs="+", default=[50_000, 200_000, 800_000])
    ap.add_argument("--plain-max", type=int, default=250_000, help="largest mesh for the plain assembly")
    ap.add_argument("--plain-solve-max", type=int, default=250_000, help="largest mesh for the plain step")
    args = ap.parse_args()
    states = ("stripe", "fluidized") if args.state == "both" else (args.state,)
    print(f"{'state':>9} {'nodes':>8} {'setup':>7} {'asm fast':>9} {'asm plain':>10} {'step':>8} {'newton':>7}"
          f" {'per it':>7} {'krylov/it':>9} {'rel.res':>8} {'plain step':>10} {'plain its':>9} {'ratio':>6}"
          f" {'peak GB':>8}", flush=True)
    for name in states:
        for n in args.nodes:
            t = time.perf_counter()
            dom, params, stepper, u0 = (stripe if name == "stripe" else fluidized)(n)
            setup = time.perf_counter() - t
            state = stepper.initial_state(u0)
            a0, hist = stepper.history(state, 0.1)
            t_asm, _ = best_of(lambda: stepper.residual(u0, hist, a0, 0.1))
            t_plain = float("nan")
            if dom.ndof <= args.plain_max:
                t_plain, _ = best_of(lambda: reference_evaluate(dom, params, u0), repeat=1)
            t_step, rep, rel = fast_step(stepper, u0, 0.1)
            plain, plain_its = float("nan"), 0
            if name == "fluidized" and dom.ndof <= args.plain_solve_max:
                t = time.perf_counter()
                plain_its, _, _ = plain_step(dom, params, stepper, u0, 0.1, max(rel, 1e-8))
                plain = time.perf_counter() - t
            its = rep.newton
            print(f"{name:>9} {dom.ndof:>8} {setup:>7.2f} {t_asm:>9.3f} {t_plain:>10.3f} {t_step:>8.2f} {its:>7d}"
                  f" {t_step / its:>7.3f} {rep.krylov / its:>9.1f} {rel:>8.1e} {plain:>10.2f} {plain_its:>9d}"
                  f" {plain / t_step:>6.1f} {peak_gb():>8.2f}", flush=True)


if __name__ == "__main__":
    main()
