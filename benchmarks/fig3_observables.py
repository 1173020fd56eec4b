"""The observables of a Fig. 3 run, as the tables of docs/adaptive.md give them.

    python benchmarks/fig3_observables.py RUN_DIR [--times 170,300,500] [--from-t 150]

Reads RUN_DIR/diagnostics.csv, front.npz and (adaptive runs) adaptations.csv, and prints one
quantity per line:
* the onset (first t with the rms of x0 >= 1), the growth rate of that rms fitted where it lies
  in [0.05, 2] (`sweep.run_quantities`), and the first t with rms >= 5 and >= 10;
* the speed: the slope of the mean A-centroid over t = 150-300;
* at each of --times: the rms and peak-to-peak of x0, the number of fingers, h_max, the nodes
  and the step size;
* the dominant wavelength 2 pi / q from --from-t on, as the times where it changes (a value
  held for less than 5 time units is skipped);
* nodes (mean, max), steps, mean dt, adaptations (count, seconds, transfer error median and
  max), wall time and the largest |mass drift|.
"""
import argparse
import os
import sys

import numpy as np

from fem_avalanche.runner.analysis import fit_slope
from fem_avalanche.runner.output import read_diagnostics
from fem_avalanche.study.sweep import run_quantities

HOLD = 5.0  # shortest time a dominant wavelength must last to count as a change


def first_above(t, y, level):
    i = np.flatnonzero(y >= level)
    return float(t[i[0]]) if len(i) else float("nan")


def wavelength_history(t, q, t_from):
    """[(t, wavelength)] where the dominant wavelength changes, from t_from on."""
    keep = t >= t_from
    t, lam = t[keep], np.where(q[keep] > 0, 2 * np.pi / np.maximum(q[keep], 1e-300), np.nan)
    runs, start = [], 0
    for i in range(1, len(t) + 1):
        if i == len(t) or not np.isclose(lam[i], lam[start], equal_nan=True):
            runs.append((t[start], t[i - 1], lam[start]))
            start = i
    out = []
    for a, b, v in runs:
        if (b - a >= HOLD or (a, b, v) == runs[-1]) and not (out and np.isclose(out[-1][1], v, equal_nan=True)):
            out.append((float(a), float(v)))
    return out


def observables(run_dir: str, times: list[float], t_from: float) -> list[tuple[str, str]]:
    d = read_diagnostics(os.path.join(run_dir, "diagnostics.csv"))
    t = d["t"]
    if len(t) == 0:
        raise SystemExit(f"{run_dir}: diagnostics.csv has no steps")
    with np.load(os.path.join(run_dir, "front.npz")) as f:
        front = dict(t=f["t"], x0=f["x0"])
    q = run_quantities(d, front)
    rms = d["x0_rms"]
    rows = [("onset (rms of x0 = 1)", f"{q['onset_time']:.1f}"),
            ("growth rate (rms in [0.05, 2])", f"{q['growth_rate']:.4f}"),
            ("rms of x0 = 5 / 10 at t", f"{first_above(t, rms, 5.0):.1f} / {first_above(t, rms, 10.0):.1f}"),
            ("speed, t = 150-300", f"{fit_slope(t, d['centroid_x_mean'], t_from=150.0, t_to=300.0):.4f}"
             if t[-1] >= 300.0 else "not reached")]
    for T in times:
        if T > t[-1] + 1e-9:
            rows.append((f"t = {T:g}", f"not reached (the run ends at t = {t[-1]:g})"))
            continue
        i = int(np.argmin(np.abs(t - T)))
        j = int(np.argmin(np.abs(front["t"] - T)))
        x0 = front["x0"][j]
        rows.append((f"t = {t[i]:g}: rms / peak-to-peak of x0, fingers, h_max, nodes, dt",
                     f"{rms[i]:.3g} / {np.nanmax(x0) - np.nanmin(x0):.3g}, {int(d['fingers'][i])},"
                     f" {d['h_max'][i]:.3g}, {int(d['nodes'][i])}, {d['dt'][i]:.3g}"))
    hist = wavelength_history(t, d["x0_q_dominant"], t_from)
    rows.append((f"dominant wavelength from t = {t_from:g}", ", ".join(f"{v:.4g} from t = {a:.0f}" for a, v in hist)))
    nodes = d["nodes"]
    rows += [("nodes: mean, max", f"{nodes.mean():.0f}, {nodes.max():.0f}"),
             ("steps, mean dt", f"{len(t)}, {t[-1] / len(t):.3f}")]
    ad = os.path.join(run_dir, "adaptations.csv")
    if os.path.exists(ad):
        a = np.atleast_1d(np.genfromtxt(ad, delimiter=",", names=True))
        if a.size:
            rows.append(("adaptations, their seconds, transfer error median / max",
                         f"{a.size}, {a['seconds'].sum():.0f}, {np.median(a['transfer_error']):.2f}"
                         f" / {a['transfer_error'].max():.2f}"))
    rows += [("wall time", f"{d['wall_seconds'][-1] / 60:.1f} min to t = {t[-1]:g}"),
             ("largest |mass drift|", f"{np.abs(d['mass_drift']).max():.1e}")]
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--times", default="170,300,500", help="comma-separated times for the rows at given t")
    ap.add_argument("--from-t", type=float, default=150.0, help="the wavelength history starts here")
    args = ap.parse_args(argv)
    try:
        times = [float(s) for s in args.times.split(",") if s.strip()]
    except ValueError:
        ap.error(f"--times {args.times!r}: not a comma-separated list of numbers")
    for name in ("diagnostics.csv", "front.npz"):
        if not os.path.isfile(os.path.join(args.run_dir, name)):
            ap.error(f"{args.run_dir}: no {name} (not a run directory?)")
    for key, value in observables(args.run_dir, times, args.from_t):
        print(f"{key}: {value}")


if __name__ == "__main__":
    sys.exit(main())
