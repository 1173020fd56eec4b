"""The stability map as a picture: q* over (alpha, delta0) from one sweep, and the threshold
alpha_c(delta0) from another (the paper's Fig. 2 inset extended to a phase diagram).

    fem-avalanche sweep examples/stability_map.toml --out runs/stability_map
    fem-avalanche sweep examples/stability_threshold.toml --out runs/stability_threshold
    python examples/stability_map_plot.py runs/stability_map runs/stability_threshold [--out map.png]
"""
import argparse
import csv
import os
import sys

from fem_avalanche.viz import plots


def rows(sweep_dir: str) -> list[dict]:
    path = os.path.join(sweep_dir, "summary.csv")
    if not os.path.isfile(path):
        sys.exit(f"error: {path}: no sweep summary (run the sweep first)")
    with open(path, newline="") as f:
        return [r for r in csv.DictReader(f) if r["status"] == "ok"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("map_dir", help="the stability_map.toml sweep's output")
    ap.add_argument("threshold_dir", help="the stability_threshold.toml sweep's output")
    ap.add_argument("--out", default=None, help="picture (default: MAP_DIR/stability_map.png)")
    args = ap.parse_args(argv)
    grid, threshold = rows(args.map_dir), rows(args.threshold_dir)
    out = plots.stability_map(grid, threshold, args.out or os.path.join(args.map_dir, "stability_map.png"))
    for r in sorted(threshold, key=lambda r: float(r["delta0"])):
        print(f"delta0 = {float(r['delta0']):g}: alpha_c = {r['alpha_c'] or '-'}"
              f" (reduced theory {r['alpha_c_reduced'] or '-'})")
    print(f"written: {out}")


if __name__ == "__main__":
    main()
