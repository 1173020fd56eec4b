"""``sweep``: a family of members on Dask (a LocalCluster, or --scheduler ADDRESS)."""
from __future__ import annotations

import os
import sys
import time

from .common import UsageError, duration, log


class SweepProgress:
    """members done / running / failed of total, with an ETA, on stderr."""

    def __init__(self, stream=sys.stderr):
        self.stream, self.start = stream, time.perf_counter()

    def __call__(self, done, running, failed, total, eta):
        eta_text = "" if eta is None else f", ETA {duration(eta)}"
        self.stream.write(f"[sweep] {done}/{total} done, {running} running, {failed} failed{eta_text}"
                          f" ({time.perf_counter() - self.start:.0f} s)\n")
        self.stream.flush()


def cmd_sweep(args) -> int:
    from ..study import ensemble
    from ..study import sweep as sweep_mod
    from ..viz import plots

    if args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    if args.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {args.retries}")
    if not args.out:
        raise UsageError("--out must name a directory")
    spec = sweep_mod.load(args.sweep)
    for member in spec["members"]:  # every member checked before any work is spent
        sweep_mod.validate(member)
    os.makedirs(os.path.join(args.out, ensemble.MEMBERS), exist_ok=True)
    log(f"sweep: {len(spec['members'])} {spec['kind']} members varying {', '.join(spec['varied'])}"
        f" on {args.scheduler or f'a LocalCluster of {args.workers} processes'}")
    rows = ensemble.run(spec, args.out, workers=args.workers, scheduler=args.scheduler, retries=args.retries,
                        progress=SweepProgress())
    plots.sweep_summary(rows, spec["varied"], spec["extract"], os.path.join(args.out, "summary.png"))
    failed = [r for r in rows if r["status"] != "ok"]
    print(f"sweep: {len(rows) - len(failed)} of {len(rows)} members succeeded\n"
          + "".join(f"  failed: {r['name']} ({', '.join(f'{k} = {r[k]}' for k in spec['varied'])}): {r['message']}\n"
                    for r in failed)
          + f"  written: {os.path.join(args.out, 'summary.csv')}, summary.png, members/")
    return 1 if failed else 0


def register(sub, finite) -> None:
    sw = sub.add_parser("sweep", help="a family of runs, solitons or stability curves on Dask (sweep file)")
    sw.add_argument("sweep", help="sweep file (TOML: [sweep] kind, base, mode; [set]; [vary])")
    sw.add_argument("--out", required=True, help="output directory (members/NAME/, summary.csv, summary.png)")
    sw.add_argument("--workers", type=int, default=2, help="worker processes of the LocalCluster (default 2)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a running Dask scheduler, e.g. tcp://127.0.0.1:8786 (instead of a LocalCluster)")
    sw.add_argument("--retries", type=int, default=2, help="times a member is retried when its worker dies")
    sw.set_defaults(func=cmd_sweep)
