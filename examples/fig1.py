"""The paper's Fig. 1 pairs (m, V) against our solitons, for several phi (the paper gives none).

    python examples/fig1.py [--phi 0.4 0.5 0.6] [--dx 0.5] [--x-min -300] [--beta -2] [--short]

``--short`` (the test's mode): phi = 0.5 and the alpha = 0.025 case only, at dx = 0.5.

Paper (its beta = 2 is our beta = -2, see docs/paper.md): delta0 = 1, alpha = 0.08: (m, V) = (147.7,
2.72) and (211, 3.12); delta0 = 1.15, alpha = 0.025: (62, 0.86). h0 is not given, so each case
prescribes m (h0 free). Route: the Fig. 3-parameter soliton on h0 = 2.285, continued in m to 60
(past the fold of h0(m)), then in the parameters at fixed m (``continue_parameters``), then in m
to the paper's value. Prints one row per (phi, case); ``main`` returns them.
"""
import argparse

from fem_avalanche.onedim import soliton
from fem_avalanche.solver import model

CASES = [(1.0, 0.08, 147.7, 2.72), (1.0, 0.08, 211.0, 3.12), (1.15, 0.025, 62.0, 0.86)]


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phi", type=float, nargs="+", default=[0.4, 0.5, 0.6])
    ap.add_argument("--dx", type=float, default=0.5)
    ap.add_argument("--x-min", type=float, default=-300.0)
    ap.add_argument("--beta", type=float, default=-2.0, help="our beta (-2: docs/paper.md)")
    ap.add_argument("--short", action="store_true", help="one phi, one case (the test's mode)")
    args = ap.parse_args(argv)
    cases = CASES[2:] if args.short else CASES
    if args.short:
        args.phi, args.dx = [0.5], 0.5
    start = soliton.soliton_with_mass(model.Parameters(), 60.0, dx=args.dx, x_min=args.x_min)
    print(f"{'phi':>5} {'delta0':>6} {'alpha':>6} {'m':>7} {'V paper':>8} {'V ours':>8} {'rel.diff':>8}"
          f" {'h0':>7} {'h_max':>7} {'(h_max-h0)/h0':>13}", flush=True)
    rows = []
    for phi in args.phi:
        reached = {}
        for delta0, alpha, m, V_paper in cases:
            target = model.Parameters(alpha=alpha, phi=phi, delta0=delta0, beta=args.beta)
            try:
                s = reached.get((delta0, alpha)) or soliton.continue_parameters(start, target)
                s = soliton.soliton_with_mass(target, m, start=s)
                reached[(delta0, alpha)] = s
                rows.append(dict(phi=phi, delta0=delta0, alpha=alpha, m=m, V_paper=V_paper, V=s.V, h0=s.h0,
                                 h_max=s.h_max))
                print(f"{phi:>5g} {delta0:>6g} {alpha:>6g} {m:>7g} {V_paper:>8.3g} {s.V:>8.4g}"
                      f" {s.V / V_paper - 1:>+8.1%} {s.h0:>7.4g} {s.h_max:>7.4g} {(s.h_max - s.h0) / s.h0:>13.2f}",
                      flush=True)
            except soliton.SolitonError as exc:
                print(f"{phi:>5g} {delta0:>6g} {alpha:>6g} {m:>7g} {V_paper:>8.3g}   none: {str(exc)[:80]}", flush=True)
                rows.append(dict(phi=phi, delta0=delta0, alpha=alpha, m=m, V_paper=V_paper, V=None, error=str(exc)))
    return rows


if __name__ == "__main__":
    main()
