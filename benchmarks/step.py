"""Cost of one implicit step on periodic meshes: fast assembly vs plain skfem.asm, solve, Newton.

    python benchmarks/step.py [--nodes 50000 200000 800000] [--plain-max 250000]

For each mesh (structured periodic rectangle, a fluidized stripe with 1% noise across it) it
prints seconds per Jacobian+residual assembly (fast, and plain ``skfem.asm`` of the weak forms
up to --plain-max nodes), per AMG-GMRES linear solve, per Newton iteration, the Newton and
Krylov iterations of one backward-Euler step of dt = 0.1, and the peak resident memory so far.
"""
import argparse
import resource
import time

import numpy as np

from fem_avalanche import config
from fem_avalanche.assembly import reference_evaluate
from fem_avalanche.simulation import Simulation


def best_of(f, repeat=3):
    out, best = None, np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, nargs="+", default=[50_000, 200_000, 800_000])
    ap.add_argument("--plain-max", type=int, default=250_000)
    args = ap.parse_args()
    print(f"{'nodes':>8} {'asm fast':>9} {'asm plain':>10} {'solve':>8} {'newton it':>10}"
          f" {'newton/step':>12} {'krylov/newton':>14} {'peak MB':>8}")
    for n in args.nodes:
        ny = int(np.sqrt(n / 1.25))
        nx = int(round(n / ny))
        cfg = config.defaults().updated(mesh=dict(Lx=float(nx), Ly=float(ny), dx=1.0),
                                        initial=dict(x_center=nx / 4.0, noise=0.01), solver=dict(linear="amg"))
        sim = Simulation(cfg)
        st = sim.stepper
        state = st.initial_state(sim.initial(sim.domain))
        u = state.u
        a0, hist = st.history(state, 0.1)
        t_asm, (R, J) = best_of(lambda: st.residual(u, hist, a0, 0.1))
        t_plain = float("nan")
        if sim.system.n <= args.plain_max:
            t_plain, _ = best_of(lambda: reference_evaluate(sim.domain, sim.params, u), repeat=1)
        st.linear.new_step(0.1)
        t_solve, (du, rep) = best_of(lambda: st.linear.solve(J, -R), repeat=1)  # includes AMG setup
        t0 = time.perf_counter()
        _, report = st.step(state, 0.1)
        t_step = time.perf_counter() - t0
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"{sim.system.n:>8} {t_asm:>9.3f} {t_plain:>10.3f} {t_solve:>8.3f}"
              f" {t_step / report.newton_iterations:>10.3f} {report.newton_iterations:>12d}"
              f" {report.krylov_iterations / report.newton_iterations:>14.1f} {peak:>8.0f}", flush=True)


if __name__ == "__main__":
    main()
