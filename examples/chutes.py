"""Avalanches on irregular chutes: run one of the chute examples, render it, summarize it.

    python examples/chutes.py obstacle   --out runs/obstacle     # splits around a cylinder (~2 min)
    python examples/chutes.py runout     --out runs/runout       # flattens out and stops (~30 s)
    python examples/chutes.py converging --out runs/converging   # funnelled into a neck (~40 s)

Each runs ``examples/NAME.toml`` (ParaView: DIR/fields.pvd), draws h at three times
(DIR/h_t*.png, grey: white = thick) and the front plots. The runout example also writes its
deposit, h averaged across the chute against x, to DIR/deposit.csv, and prints where the
deposit ends and when the avalanche stopped (A_max < 1e-3). ``--short`` (the test's mode) runs
to t = 2 only.
"""
import argparse
import glob
import os
import sys

import meshio
import numpy as np

from fem_avalanche.cli import main as cli
from fem_avalanche.files import write_csv
from fem_avalanche.runner.output import read_diagnostics

HERE = os.path.dirname(os.path.abspath(__file__))
TIMES = {"obstacle": "0,16,30", "runout": "0,20,80", "converging": "0,14,30"}


def deposit(out: str, h0: float, bins: int = 240) -> tuple[np.ndarray, np.ndarray]:
    """Cross-chute mean of h in x-bins, from the last frame."""
    m = meshio.read(sorted(glob.glob(os.path.join(out, "fields_*.vtu")))[-1])
    x, h = m.points[:, 0], m.point_data["h"]
    edges = np.linspace(x.min(), x.max(), bins + 1)
    k = np.clip(np.digitize(x, edges) - 1, 0, bins - 1)
    mean = np.bincount(k, h, bins) / np.maximum(np.bincount(k, minlength=bins), 1)
    return 0.5 * (edges[1:] + edges[:-1]), mean


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name", choices=sorted(TIMES))
    ap.add_argument("--out", required=True)
    ap.add_argument("--short", action="store_true", help="to t = 2 only (the test's mode)")
    args = ap.parse_args()
    short = ["--set", "time.t_end=2.0", "--set", "output.interval=1.0"] if args.short else []
    rc = cli(["run", os.path.join(HERE, f"{args.name}.toml"), "--out", args.out] + short)
    if rc:
        sys.exit(rc)
    cli(["render", args.out, "--times", "0,1,2" if args.short else TIMES[args.name]])
    if args.name == "runout":
        from fem_avalanche.config import loader as config
        h0 = config.load(os.path.join(args.out, "config.toml")).initial.h0
        xb, hb = deposit(args.out, h0)
        write_csv(os.path.join(args.out, "deposit.csv"), [dict(x=a, h_mean=b) for a, b in zip(xb, hb)])
        d = read_diagnostics(os.path.join(args.out, "diagnostics.csv"))
        stopped = d["t"][np.flatnonzero(d["A_max"] < 1e-3)[0]] if (d["A_max"] < 1e-3).any() else float("nan")
        thick = xb[hb > h0 + 0.1]
        print(f"runout: deposit (h > h0 + 0.1) ends at x = {thick.max() if len(thick) else float('nan'):.1f},"
              f" peak h = {hb.max():.3f} at x = {xb[np.argmax(hb)]:.1f}; A_max < 1e-3 from t = {stopped:.1f};"
              f" A_max at the end {d['A_max'][-1]:.1e}\n  written: {os.path.join(args.out, 'deposit.csv')}")
