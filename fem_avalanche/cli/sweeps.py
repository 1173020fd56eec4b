"""``sweep``: a family of members on Dask (a LocalCluster, or --scheduler ADDRESS)."""
from __future__ import annotations

import os

from ..study import studies


def cmd_sweep(args) -> int:
    done = studies.sweep(args.sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                             retries=args.retries)
    failed = done.failed
    print(f"sweep: {len(done.rows) - len(failed)} of {len(done.rows)} members succeeded\n"
          + "".join(f"  failed: {r['name']} ({', '.join(f'{k} = {r[k]}' for k in done.varied)}): {r['message']}\n"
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
