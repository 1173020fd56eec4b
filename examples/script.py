"""A run from Python: the quick start, then the final state read from memory, not from files.

    python examples/script.py [--short] [--out runs/script] [--force]

``main`` returns what it prints: the final time, the front speed, h_max, A_max and the mass.
"""
import argparse
import os
import sys

import fem_avalanche as fa

QUICKSTART = os.path.join(os.path.dirname(os.path.abspath(__file__)), "quickstart.toml")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/script")
    ap.add_argument("--short", action="store_true", help="a few time units only (the test's mode)")
    ap.add_argument("--force", action="store_true", help="replace the results of an earlier run in --out")
    args = ap.parse_args(argv)

    cfg = fa.load_config(QUICKSTART, {"time.t_end": 5.0 if args.short else 60.0})
    sim = fa.Simulation(cfg)
    summary = sim.run(args.out, overwrite=args.force)  # fields.pvd (ParaView), diagnostics.csv, checkpoint.npz
    mass = sim.system.total_mass(sim.state.u)           # int h dx, exact up to round-off
    print(f"t = {summary.t:g}: front speed {summary.front_speed:.3f}, h_max {sim.h.max():.3f},"
          f" A_max {sim.A.max():.3f}, mass {mass:.6f} (drift {summary.mass_drift:+.1e})")
    return dict(t=summary.t, front_speed=summary.front_speed, h_max=float(sim.h.max()), A_max=float(sim.A.max()),
                mass=float(mass), mass_drift=summary.mass_drift)


if __name__ == "__main__":
    try:
        main()
    except fa.AvalancheError as exc:  # a used --out, a stopped run: one line, its exit code
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
