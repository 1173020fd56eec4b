"""Where one evaluation of F and J goes, per scheme: the element kernels and the rest.

    python benchmarks/jacobian_parts.py [--nodes 60000] [--threads 1] [--repeat 9]

On the fluidized periodic square of benchmarks/step.py: F(u) and F(u) with J for the lumped scheme
and for the default (Gauss) rules, then the default's element pass alone
(``kernels.gauss_assembly``: the Gauss rules' terms, each summed onto the pattern where it falls),
with the reaction and without it (the mobility's share). Milliseconds, best of --repeat, in one
process.
"""
import argparse
import time

import numba
import numpy as np
from step import fluidized

from fem_avalanche.solver import kernels as K
from fem_avalanche.solver.assembly import P1System


def best(f, repeat):
    out = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - t)
    return 1e3 * out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=60000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args(argv)
    numba.set_num_threads(args.threads)
    dom, params, _, u = fluidized(args.nodes)
    r = args.repeat
    for name, rules in (("lumped", ("nodal", "centroid")), ("default", ("gauss", "gauss"))):
        S = P1System(dom, params, reaction=rules[0], mobility=rules[1])
        S.evaluate(u)
        S.evaluate(u, False)
        print(f"{name}: F {best(lambda: S.evaluate(u, False), r):.2f} ms, F and J"
              f" {best(lambda: S.evaluate(u), r):.2f} ms ({S.n} nodes, {S.t.shape[1]} elements,"
              f" {args.threads} thread(s))")
    h, A = S.split(u)
    p = params

    def element_pass(reaction, jacobian):
        return K.gauss_assembly(h, A, S.t, S.G, S.area, p.alpha, S._inv_phi, S._delta0, p.beta, S._rule_g,
                                (S.gauss_phi, S.gauss_w), S.pos, S.laplace, reaction, jacobian)

    parts = {
        "the Gauss rules' element pass, F": lambda: element_pass(True, False),
        "the Gauss rules' element pass, F and J": lambda: element_pass(True, True),
        "the same without the reaction (the mobility's), F and J": lambda: element_pass(False, True),
    }
    for name, f in parts.items():
        f()
        print(f"  {name}: {best(f, r):.2f} ms")


if __name__ == "__main__":
    main()
