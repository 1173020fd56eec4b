"""The linear theory checked by the 2D solver: growth rates of transverse modulations of a soliton.

    python examples/growth_rate.py [--q 0.06 0.08 0.1 0.15] [--dx 0.5] [--out growth_rate.csv] [--short]

For each q the soliton (delta0 1.15, alpha 0.08, beta -2, phi 0.5, trapped mass m = 102, the
case of docs/stability.md) is extruded on a periodic strip one wavelength 2 pi/q wide,
perturbed at that wavenumber and run by the 2D solver (growth.measure: lab frame, moving
window, fixed BDF2 steps). The table compares the fitted rate with lambda(q) from
stability.py on the line mesh; rate_early / rate_late are the fits on the two halves of the fit
window (equal when the growth is exponential); ``main`` returns the rows. The step is the
largest on which the front crosses at most a quarter cell (``growth.step_for``; 0.05 here), the
scheme the default one (``--lumped``: the lumped one). About 2-3 minutes per q at dx = 0.5 on one
thread (q = 0.06: 68 250 nodes, 800 steps, 136 s).
``--short`` (the test's mode, seconds): q = 0.15 on a coarse half-strip to t = 4, a smoke test only.
"""
import argparse
import csv
import os

from fem_avalanche.config.settings import SchemeSettings
from fem_avalanche.onedim import soliton, stability
from fem_avalanche.solver import model
from fem_avalanche.study import growth


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--q", type=float, nargs="+", default=[0.06, 0.08, 0.1, 0.15])
    ap.add_argument("--alpha", type=float, default=0.08)
    ap.add_argument("--delta0", type=float, default=1.15)
    ap.add_argument("--beta", type=float, default=-2.0)
    ap.add_argument("--m", type=float, default=102.0, help="trapped mass of the soliton")
    ap.add_argument("--dx", type=float, default=0.5, help="2D mesh size (cells are square)")
    ap.add_argument("--dx-1d", type=float, default=0.25, help="line mesh of the soliton and lambda(q)")
    ap.add_argument("--x-min", type=float, default=-150.0, help="outflow end of the 2D strip")
    ap.add_argument("--dt", type=float, default=None,
                    help="fixed step (default: the front crosses at most a quarter cell a step)")
    ap.add_argument("--t-end", type=float, default=40.0)
    ap.add_argument("--start", choices=("mode", "shift"), default="mode")
    ap.add_argument("--half", action="store_true", help="walled half-strip [0, pi/q]: same mode, half the cost")
    ap.add_argument("--lumped", action="store_true", help="the 2D solver with the lumped scheme (default: the default)")
    ap.add_argument("--out", default="growth_rate.csv")
    ap.add_argument("--short", action="store_true", help="one q, coarse and brief (the test's mode)")
    args = ap.parse_args(argv)
    if args.short:
        args.q, args.dx, args.dx_1d, args.x_min = [0.15], 0.5, 0.5, -60.0
        args.dt, args.t_end, args.half = 0.2, 4.0, True
    if os.path.exists(args.out):
        ap.error(f"--out {args.out} exists; choose another file (earlier results are kept)")

    params = model.Parameters(alpha=args.alpha, delta0=args.delta0, beta=args.beta)
    sol = soliton.reach(params, m=args.m, dx=args.dx_1d, x_min=-200.0)
    theory = stability.TransverseStability(sol)
    print(f"soliton: m = {sol.m:.2f}, h0 = {sol.h0:.4f}, V = {sol.V:.4f}", flush=True)
    head = ("q", "lambda_1d", "rate_2d", "rel_diff", "rate_early", "rate_late", "nodes", "steps", "seconds")
    print(" ".join(f"{h:>10}" for h in head), flush=True)
    rows = []
    for q in args.q:
        lam = theory.leading(q).lam.real
        g = growth.measure(sol, q, dx=args.dx, x_min=args.x_min, x_max=12.0, dt=args.dt,
                           t_end=args.t_end, start=args.start, every=0.5, fit_from=0.25,
                           half=args.half, scheme=SchemeSettings.lumped() if args.lumped else None)
        row = dict(q=q, lambda_1d=lam, rate_2d=g.rate, rel_diff=g.rate / lam - 1.0,
                   rate_early=g.rate_early, rate_late=g.rate_late, nodes=g.nodes, steps=g.steps,
                   seconds=round(g.seconds))
        rows.append(row)
        print(" ".join(f"{row[h]:>10.5g}" if isinstance(row[h], float) else f"{row[h]:>10}" for h in head),
              flush=True)
    with open(args.out + ".part", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=head)
        w.writeheader()
        w.writerows(rows)
    os.replace(args.out + ".part", args.out)
    print(f"wrote {args.out}")
    return rows


if __name__ == "__main__":
    main()
