"""How long the documented commands take: the one source of the wall times the docs quote.

    python benchmarks/timings.py --out DIR                   # every case but the long ones
    python benchmarks/timings.py --case soliton-h0 --out DIR  # one case (repeatable)
    python benchmarks/timings.py --long --out DIR            # also the Fig. 3 runs (hours)
    python benchmarks/timings.py --short --out DIR           # each case shortened: the test's mode

Each case runs its command as a user would (a fresh process, defaults), in DIR/<case>. The
table (DIR/timings.md, also printed) gives, per case, the wall time, the CPU time of the
command's processes and the machine's load average before it started (1 minute) and when it
ended (1, 5, 15 minutes): a load above what the case itself uses (about 1 for one process, 2
for the sweep, the tests and the 2D runs' threads) says the machine was shared. Above the
table: the date, the commit, the CPU, the cores and the memory.
"""
import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EX = os.path.join(ROOT, "examples")
FA = ["fem-avalanche"]
FIG1 = ["--alpha", "0.08", "--delta0", "1", "--beta", "-2", "--phi", "0.5"]
SHORT_RUN = ["--set", "time.t_end=2.0", "--set", "output.interval=1.0"]

# name: (what the docs say it is, command (OUT: the case's directory), the --short additions, long)
CASES = {
    "quickstart": ("the README's quick start run (150 x 4, 2709 nodes, t = 60)",
                   FA + ["run", f"{EX}/quickstart.toml", "--out", "OUT"], SHORT_RUN, False),
    "soliton-h0": ("soliton on h0 = 2.285, Fig. 3 parameters, resolved",
                   FA + ["soliton", "--h0", "2.285", "--out", "OUT"], ["--dx", "0.5", "--branch", "small"], False),
    "soliton-m": ("soliton of m = 147.7, Fig. 1 parameters (delta0 = 1, alpha = 0.08), resolved",
                  FA + ["soliton", *FIG1, "--m", "147.7", "--out", "OUT"], ["--dx", "0.5"], False),
    "stability": ("stability curve (61 q) of m = 102 at alpha = 0.08, delta0 = 1.15, resolved",
                  FA + ["stability", "--alpha", "0.08", "--delta0", "1.15", "--m", "102", "--out", "OUT"],
                  ["--dx", "0.5", "--q", "0:0.1:5"], False),
    "stability-scan": ("q*(alpha) at m = 102, delta0 = 1.15, alpha = 0.04 ... 0.14 (6 values)",
                       FA + ["stability-scan", "--delta0", "1.15", "--m", "102", "--alpha-range", "0.04:0.14:6",
                             "--out", "OUT"], ["--dx", "0.5"], False),
    "fig1.py": ("examples/fig1.py: eight Fig. 1 points at two values of phi",
                [sys.executable, f"{EX}/fig1.py"], ["--short"], False),
    "fig1.py-dx0.25": ("examples/fig1.py --dx 0.25 (a line from -300 to 30)",
                       [sys.executable, f"{EX}/fig1.py", "--dx", "0.25"], ["--short"], False),
    "figure-fig1-quick": ("fem-avalanche figure fig1 --quick",
                          FA + ["figure", "fig1", "--quick", "--out", "OUT/fig1.png"], [], False),
    "figure-fig1": ("fem-avalanche figure fig1 (converged)",
                    FA + ["figure", "fig1", "--out", "OUT/fig1.png"], ["--quick"], False),
    "figure-fig2-quick": ("fem-avalanche figure fig2 --quick",
                          FA + ["figure", "fig2", "--quick", "--out", "OUT/fig2.png"], [], False),
    "figure-fig2": ("fem-avalanche figure fig2 (converged)",
                    FA + ["figure", "fig2", "--out", "OUT/fig2.png"], ["--quick"], False),
    "figure-fig3-quick": ("fem-avalanche figure fig3 --quick (its reduced case run: 300 x 225, dx = 2, t = 180)",
                          FA + ["figure", "fig3", "--quick", "--out", "OUT/fig3.png"], [], False),
    "sweep-quickstart": ("examples/sweep_quickstart.toml on 2 workers",
                         FA + ["sweep", f"{EX}/sweep_quickstart.toml", "--workers", "2", "--out", "OUT"],
                         [], False),  # already short (about a minute)
    "chute-runout": ("examples/chutes.py runout (straight chute, t = 80)",
                     [sys.executable, f"{EX}/chutes.py", "runout", "--out", "OUT"], ["--short"], False),
    "chute-converging": ("examples/chutes.py converging (t = 30)",
                         [sys.executable, f"{EX}/chutes.py", "converging", "--out", "OUT"], ["--short"], False),
    "chute-obstacle": ("examples/chutes.py obstacle (cylinder, t = 30)",
                       [sys.executable, f"{EX}/chutes.py", "obstacle", "--out", "OUT"], ["--short"], False),
    "tests": ("the default test suite (python -m pytest -q: two workers)",
              [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", os.path.join(ROOT, "tests")],
              ["-k", "architecture"], False),
    "fig3-strip": ("a strip member of the Fig. 3 ensembles (600 x 150, dx = 2, t = 500)",
                   FA + ["run", f"{EX}/fig3.toml", "--set", "mesh.Ly=150.0", "--set", "mesh.dx=2.0", "--out", "OUT"],
                   SHORT_RUN, True),
    "fig3-adaptive": ("examples/fig3_adaptive.toml (600 x 450, dx_min = 0.5, t = 500)",
                      FA + ["run", f"{EX}/fig3_adaptive.toml", "--set", "adapt.dx_min=0.5", "--set",
                            "adapt.body_dx=0", "--set", "time.rtol=0.01", "--set", "time.atol=0.01", "--set",
                            "adapt.grad_h=0.2", "--set", "adapt.grad_A=0.05", "--set", "initial.noise_length=8.0",
                            "--out", "OUT"],
                      SHORT_RUN, True),
}


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
        with open("/proc/meminfo") as f:
            mem = next(int(ln.split()[1]) for ln in f if ln.startswith("MemTotal")) / 2**20
    except (OSError, StopIteration):
        mem = float("nan")
    commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    return dict(date=time.strftime("%Y-%m-%d %H:%M"), commit=commit, cpu=cpu, cores=os.cpu_count(),
                memory_gb=round(mem, 1), python=platform.python_version())


def run_case(name: str, out: str, short: bool) -> dict:
    what, argv, extra, _ = CASES[name]
    where = os.path.join(out, name)
    os.makedirs(where, exist_ok=True)
    argv = [a.replace("OUT", where) for a in argv] + (extra if short else [])
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=where, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:  # said, and kept out of the table; the other cases still run
        print(f"{name}: {' '.join(argv)} failed (exit {done.returncode}): {(done.stdout + done.stderr)[-600:]}",
              file=sys.stderr)
        return None
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return dict(case=name, what=what, wall_s=round(wall, 1), cpu_s=round(cpu, 1), load_before=round(load, 2),
                load_after=[round(v, 2) for v in os.getloadavg()],
                command=" ".join(a.replace(ROOT + os.sep, "") for a in argv))


def table(info: dict, rows: list[dict]) -> str:
    head = (f"Measured {info['date']} at commit {info['commit']}: {info['cpu']}, {info['cores']} cores,"
            f" {info['memory_gb']} GB, Python {info['python']}.\n\n"
            "| case | what | wall | CPU | load: before; after (1, 5, 15 min) |\n|---|---|---|---|---|\n")
    return head + "".join(f"| {r['case']} | {r['what']} | {_span(r['wall_s'])} | {_span(r['cpu_s'])} |"
                          f" {r['load_before']:.2f}; {', '.join(f'{v:.2f}' for v in r['load_after'])} |\n"
                          for r in rows)


def _span(s: float) -> str:
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=sorted(CASES), action="append", help="default: all but the long ones")
    ap.add_argument("--long", action="store_true", help="also the cases that take hours (the Fig. 3 runs)")
    ap.add_argument("--short", action="store_true", help="every case shortened (seconds each): the test's mode")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    if os.path.exists(args.out) and os.listdir(args.out):
        raise SystemExit(f"--out {args.out} is not empty; choose another directory")
    names = args.case or [n for n, c in CASES.items() if args.long or not c[3]]
    info, rows = machine(), []
    failed = []
    for name in names:
        row = run_case(name, args.out, args.short)
        if row is None:
            failed.append(name)
            continue
        rows.append(row)
        print(f"{name}: {row['wall_s']} s (load {row['load_before']})", file=sys.stderr, flush=True)
    text = table(info, rows)
    with open(os.path.join(args.out, "timings.md"), "w") as f:
        f.write(text)
    with open(os.path.join(args.out, "timings.json"), "w") as f:
        json.dump(dict(machine=info, rows=rows), f, indent=1)
    print(text, end="")
    if failed:
        raise SystemExit(f"failed: {', '.join(failed)} (above)")


if __name__ == "__main__":
    sys.exit(main())
