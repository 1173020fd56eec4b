"""``doctor``: what a run or sweep directory holds and whether it can continue, changing nothing."""
from __future__ import annotations

import os

from ..errors import InputError
from ..files import CONFIG
from ..runner import checkup
from ..study import ensemble, sweep


def cmd_doctor(args) -> int:
    if os.path.isdir(os.path.join(args.dir, ensemble.MEMBERS)) and not os.path.isfile(os.path.join(args.dir, CONFIG)):
        return _sweep(args.dir)
    c = checkup.check_run(args.dir)
    print(f"{c.path}:\n" + "".join(f"  {line}\n" for line in c.holds) + (f"  {c.status}: {c.why}" if c.ok else ""))
    if not c.ok:
        raise InputError(f"{c.path} cannot continue: {c.why}")
    return 0


def _sweep(out: str) -> int:
    """One line per member: its result, else what its run directory holds."""
    members = os.path.join(out, ensemble.MEMBERS)
    names = sorted(n for n in os.listdir(members) if os.path.isdir(os.path.join(members, n)))
    broken = 0
    print(f"{out}: a sweep of {len(names)} members")
    for name in names:
        path = os.path.join(members, name)
        result = sweep.read_result(os.path.join(path, sweep.RESULT))
        if result is not None and result.get("status") in ("ok", "failed"):
            line = "finished" if result["status"] == "ok" else f"failed: {result.get('message', '')}"
        elif os.path.isfile(os.path.join(path, CONFIG)):
            c = checkup.check_run(path)
            line = c.status + ("" if c.status == checkup.FINISHED else f": {c.why}")
            broken += not c.ok
        else:
            line = "not run"
        print(f"  {name}: {line}")
    if broken:
        raise InputError(f"{out}: {broken} member(s) cannot continue (above); delete those members (the sweep"
                         " runs them again) or repair them")
    return 0


def register(sub, finite) -> None:
    dr = sub.add_parser("doctor", help="what a run or sweep directory holds and whether it can continue"
                                       " (reads only)")
    dr.add_argument("dir", help="a run's --out directory, or a sweep's")
    dr.set_defaults(func=cmd_doctor)
