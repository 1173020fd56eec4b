"""Wall time of `fem-avalanche soliton` and `stability` with defaults at the paper's Fig. 1 points.

    python benchmarks/solitons.py --out /tmp/soliton_bench            # all cases, then examples/fig1.py
    python benchmarks/solitons.py --case fig1-147.7 --no-fig1 --out D  # one case
    python benchmarks/solitons.py --short --out D                      # the test's mode (seconds)

Each case runs the CLI as a user would (automatic resolution and domain, default tolerance
1e-3), then `stability` with a curve of 61 q points on the same soliton; the stability command
finds its soliton again, so "curve" is its wall time minus the soliton's. Prints V, m, h0, the
levels and nodes the resolution took and the wall times. Issue 18's targets: a soliton in
<= 30 s, the curve in <= 30 s more, examples/fig1.py in <= 2 minutes. Results: docs/solitons.md.
"""
import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
CASES = {  # name: (alpha, delta0, m, q range of the curve)
    "fig1-147.7": (0.08, 1.0, 147.7, "0:0.12:61"),
    "fig1-211": (0.08, 1.0, 211.0, "0:0.12:61"),
    "fig1-62": (0.025, 1.15, 62.0, "0:0.06:61"),
    "fig3-116": (0.14, 1.16, 116.0, "0:0.12:61"),
}


def _timed(argv: list[str]) -> float:
    start = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed (exit {done.returncode}): {done.stderr.strip()[-300:]}")
    return wall


def run_case(name: str, out: str, short: bool = False) -> dict:
    alpha, delta0, m, q = CASES[name]
    common = ["--alpha", str(alpha), "--delta0", str(delta0), "--beta", "-2", "--phi", "0.5", "--m", str(m)]
    if short:  # a fixed coarse line and 7 wavenumbers
        common, q = common + ["--dx", "0.5"], q.rsplit(":", 1)[0] + ":7"
    sdir, tdir = os.path.join(out, name, "soliton"), os.path.join(out, name, "stability")
    t_sol = _timed(["fem-avalanche", "soliton", *common, "--out", sdir])
    t_stab = _timed(["fem-avalanche", "stability", *common, "--q", q, "--out", tdir])
    s = json.load(open(os.path.join(sdir, "soliton.json")))
    st = json.load(open(os.path.join(tdir, "stability.json")))
    return dict(case=name, V=s["V"], m=s["m"], h0=s["h0"], levels=s.get("levels"), nodes=s.get("nodes"),
                q_star=st.get("q_star"), soliton_s=t_sol, curve_s=t_stab - t_sol)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=sorted(CASES), action="append", help="default: all")
    ap.add_argument("--no-fig1", action="store_true", help="skip timing examples/fig1.py")
    ap.add_argument("--short", action="store_true", help="fig1-62 on a fixed dx = 0.5, 7 q, no fig1.py")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    if os.path.exists(args.out) and os.listdir(args.out):
        raise SystemExit(f"--out {args.out} is not empty; choose another directory")
    if args.short:
        args.case, args.no_fig1 = ["fig1-62"], True
    rows = [run_case(name, args.out, args.short) for name in (args.case or CASES)]
    keys = list(rows[0])
    print(" ".join(f"{k:>12}" for k in keys))
    for r in rows:
        print(" ".join(f"{v:>12.6g}" if isinstance(v, float) else f"{str(v):>12}" for v in r.values()), flush=True)
    if not args.no_fig1:
        wall = _timed([sys.executable, os.path.join(HERE, "..", "examples", "fig1.py")])
        print(f"examples/fig1.py: {wall:.1f} s")


if __name__ == "__main__":
    sys.exit(main())
