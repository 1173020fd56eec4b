"""Running a sweep's members on Dask: a LocalCluster by default, or any cluster by its address.

Each member is one Dask task (``sweep.run_member``), submitted with ``retries`` so that a worker
that dies is replaced and the member run again (restarting from its checkpoint); a member whose
computation fails is recorded as failed and the others go on. ``DIR/summary.csv`` is rewritten
after every member that ends, so an interrupted sweep loses nothing.
"""
from __future__ import annotations

import os
import signal
import threading
import time

from ..errors import SolveError
from ..extras import require
from ..files import write_csv
from ..progress import duration, report
from . import sweep as sweep_mod
from .sweep import SweepError

MEMBERS = "members"
STOP_GRACE = 300  # seconds a stopping sweep waits for its running members to save their state
SCHEDULER_TIMEOUT = 10  # seconds a --scheduler has to answer (Dask's default: 30, and none once connected)


class SweepStopped(SolveError):
    """A sweep stopped by Ctrl-C or SIGTERM (exit 1); its members continue when it is run again."""


def member_dir(out: str, member: dict) -> str:
    """DIR/members/NAME; a sweep made before members were named by their values keeps its folders
    (``m0003``), so that resuming it reuses what they hold."""
    path = os.path.join(out, MEMBERS, member["name"])
    legacy = os.path.join(out, MEMBERS, member["name"].split("_")[0])
    return legacy if not os.path.exists(path) and os.path.isdir(legacy) else path


def _summary_rows(out: str, spec: dict) -> list[dict]:

    rows = []
    for m in spec["members"]:
        # the varied values first; a quantity of the same name (m, h0 of a line member) is the result's
        row = dict(name=m["name"], **m["varied"])
        row.update({q: float("nan") for q in spec["extract"]}, status="pending", message="", seconds=float("nan"))
        path = os.path.join(member_dir(out, m), sweep_mod.RESULT)
        result = sweep_mod.read_result(path)
        if result is not None:
            row.update({k: v for k, v in result.items() if k in row})
        rows.append(row)
    return rows


def write_summary(out: str, spec: dict) -> list[dict]:
    rows = _summary_rows(out, spec)
    columns = ["name", *spec["varied"], "status", *spec["extract"], "seconds", "message"]
    write_csv(os.path.join(out, "summary.csv"),
              [{c: ("" if r[c] is None else r[c]) for c in columns} for r in rows], columns)
    return rows


def _progress(done: int, running: int, failed: int, total: int, eta: float | None) -> None:
    report("member", f"[sweep] {done}/{total} done, {running} running, {failed} failed"
                     + ("" if eta is None else f", ETA {duration(eta)}"),
           done=done, running=running, failed=failed, total=total, eta=eta)


def run(spec: dict, out: str, workers: int = 2, scheduler: str | None = None, retries: int = 2) -> list[dict]:
    """Run every member not yet finished; returns the summary rows."""
    distributed = require("dask.distributed")
    Client, LocalCluster, as_completed = distributed.Client, distributed.LocalCluster, distributed.as_completed

    todo = [m for m in spec["members"] if not sweep_mod.finished(member_dir(out, m), m)]
    _progress(done=len(spec["members"]) - len(todo), running=0, failed=0, total=len(spec["members"]), eta=None)
    if todo:
        cluster = None
        if scheduler is None:
            # the scheduler's HTTP server on a free port: two sweeps at once do not compete for 8787.
            # Its workers start with Ctrl-C ignored (inherited): a stop reaches them as the STOP file.
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0")
            finally:
                signal.signal(signal.SIGINT, previous)
        try:
            client = _connect(Client, scheduler or cluster, scheduler)
            with client:
                _submit(client, todo, spec, out, retries, as_completed)
        finally:
            if cluster is not None:
                cluster.close()
    return write_summary(out, spec)


def _connect(Client, address, scheduler: str | None):
    """A Client of ``address``, or a SweepError if none answers within SCHEDULER_TIMEOUT: Dask's own
    timeout covers the TCP connection, not a peer that accepts and then stays silent, so the
    connection is made on a daemon thread that is given up on."""
    box = {}

    def connect():
        try:
            box["client"] = Client(address, timeout=SCHEDULER_TIMEOUT)
        except Exception as exc:  # noqa: BLE001 (refused, unresolvable, timed out: reported below)
            box["error"] = exc
    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(SCHEDULER_TIMEOUT + 5)
    if "client" in box:
        return box["client"]
    why = "no answer" if thread.is_alive() else f"{type(box['error']).__name__}: {box['error']}"
    if scheduler is None:  # our own LocalCluster: not the user's input
        raise RuntimeError(f"could not connect to the LocalCluster ({why})")
    raise SweepError(f"--scheduler {scheduler}: no Dask scheduler answered within {SCHEDULER_TIMEOUT} s ({why})")


def _eta(durations: list[float], left: int, workers: int) -> float:
    """Seconds to go: the members left, in rounds of ``workers``, at the mean duration of the
    members that computed (those that only reread a finished run take < 10% of the longest)."""
    longest = max(durations, default=0.0)
    computed = [d for d in durations if d >= 0.1 * longest]
    return (sum(computed) / len(computed) if computed else 0.0) * left / workers


def _submit(client, todo, spec, out, retries, as_completed):
    """Submit the members, and record each as it ends. A stop (KeyboardInterrupt: Ctrl-C, SIGTERM)
    cancels the members not begun, and writes the STOP file, which the running members check after
    every step: they save their state and end (within STOP_GRACE); then SweepStopped. A second
    stop ends at once."""
    futures = {client.submit(sweep_mod.run_member, m, os.path.abspath(member_dir(out, m)), retries=retries,
                             pure=False, key=f"member-{m['name']}-{time.time_ns()}"): m for m in todo}
    stop = os.path.join(out, sweep_mod.STOP)
    try:
        _collect(client, futures, spec, out, len(todo), as_completed)
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM: the running members save their state and end
        report("member", "[sweep] stopping: the running members save their state (a second Ctrl-C kills them)")
        with open(stop, "w") as f:
            f.write("stop\n")
        try:
            pending = {f: m for f, m in futures.items() if not f.done()}
            # the members not begun yet are not begun at all: each would build its mesh only to stop
            begun = {key for keys in client.processing().values() for key in keys}
            client.cancel([f for f in pending if f.key not in begun])
            pending = {f: m for f, m in pending.items() if f.key in begun}
            for future in as_completed(pending, timeout=STOP_GRACE):
                _record(future, pending[future], out)
        except TimeoutError:
            pass
        finally:
            os.unlink(stop)
            write_summary(out, spec)
        raise SweepStopped("the sweep stopped; its running members saved their state: run the same command"
                           " to continue") from None


def _record(future, m, out) -> dict:
    """The result of a member's future (a worker that died for good: a failed result, written)."""
    try:
        return future.result()
    except Exception as exc:  # the worker died more than `retries` times, or could not run it
        return sweep_mod.write_result(member_dir(out, m), dict(
            name=m["name"], **m["varied"], status="failed", message=f"{type(exc).__name__}: {exc}"[:500]))


def _collect(client, futures, spec, out, todo: int, as_completed) -> None:
    ended, failed, durations = 0, 0, []
    total = len(spec["members"])
    base = total - todo
    # the members are submitted: say how many run before the first ends
    _progress(done=base, running=min(todo, len(client.nthreads())), failed=0, total=total, eta=None)
    for future in as_completed(futures):
        m = futures[future]
        result = _record(future, m, out)
        ended += 1
        failed += result["status"] != "ok"
        durations.append(float(result.get("seconds") or 0.0))
        write_summary(out, spec)
        workers = max(1, len(client.nthreads()))
        _progress(done=base + ended, running=min(todo - ended, workers), failed=failed, total=total,
                  eta=_eta(durations, todo - ended, workers))
