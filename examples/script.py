"""A run from Python: the quick start, then the final state read from memory, not from files.

    python examples/script.py [--short] [--out runs/script]
"""
import argparse
import os

import fem_avalanche as fa

QUICKSTART = os.path.join(os.path.dirname(os.path.abspath(__file__)), "quickstart.toml")

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--out", default="runs/script")
ap.add_argument("--short", action="store_true", help="a few time units only (the test's mode)")
args = ap.parse_args()

cfg = fa.load_config(QUICKSTART, {"time.t_end": 5.0 if args.short else 60.0})
sim = fa.Simulation(cfg)
summary = sim.run(args.out)                       # fields.pvd (ParaView), diagnostics.csv, checkpoint.npz
mass = sim.system.total_mass(sim.state.u)         # int h dx, exact up to round-off
print(f"t = {summary.t:g}: front speed {summary.front_speed:.3f}, h_max {sim.h.max():.3f},"
      f" A_max {sim.A.max():.3f}, mass {mass:.6f} (drift {summary.mass_drift:+.1e})")
