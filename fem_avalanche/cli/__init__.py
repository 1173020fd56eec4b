"""Command line: ``fem-avalanche run CONFIG.toml --out DIR [--set section.key=value ...]`` and tools.

Exit codes: 0 success; 1 a computation that stopped or failed (a run's last state is saved:
continue with --restart; SIGTERM and SIGINT stop a run this way too); 2 bad input (config, mesh,
file, argument; the one-line message names it); 3 an internal error (a bug: please report it;
``--debug`` shows the traceback).
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading

from .. import ranks
from ..errors import AvalancheError, interrupted, request_stop
from . import doctor, figures, run, solitons, sweeps
from .common import UsageError, attached, flag

__all__ = ["main", "build_parser", "UsageError"]


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad argument is one line on stderr (exit 2), not the usage text."""

    def error(self, message):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def finite(text: str) -> float:
    """An argparse type: a finite number (nan and inf are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="fem-avalanche", description=__doc__.splitlines()[0])
    ap.add_argument("--debug", action="store_true", help="show the Python traceback of an error")
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run.register(sub, finite)
    doctor.register(sub, finite)
    solitons.register(sub, finite)
    sweeps.register(sub, finite)
    figures.register(sub, finite)
    return ap


def _stop(signum, frame):
    request_stop(signal.Signals(signum).name)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if not ranks.is_root() and not args.debug:  # under mpirun, rank 0 speaks for the run
        sys.stdout = sys.stderr = open(os.devnull, "w")
    previous = {}
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (a batch system's stop, kill) and SIGINT (also in a background job, where the shell
        # ignores it) stop a run the way Ctrl-C does: the last accepted step is saved, exit 1.
        previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return _main(args)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _main(args) -> int:
    try:
        with attached():
            return args.func(args)
    except AvalancheError as exc:
        if args.debug:
            raise
        return _leave(exc.exit_code, f"error: {exc.render(flag)}")  # the arguments it names, by their flags
    except OSError as exc:  # an unwritable, missing or full output location
        if args.debug:
            raise
        return _leave(2, f"error: {exc}")
    except KeyboardInterrupt:
        if args.debug:
            raise
        return _leave(1, "error: interrupted")
    except Exception as exc:
        if args.debug:
            raise
        if interrupted(exc):  # the signal arrived inside a compiled (numba) kernel
            return _leave(1, "error: interrupted")
        return _leave(3, f"internal error: {type(exc).__name__}: {exc} (a bug; rerun with --debug for the traceback)")


def _leave(code: int, line: str) -> int:
    """Say line (rank 0) and return code. Under mpirun no rank leaves before the others have
    stopped too: mpirun ends the job at the first exit, maybe before rank 0 has written a stop's
    files and said so. A rank that stops alone (the others wait for it in a collective) says so on
    its own stderr and ends the job, which would otherwise hang."""
    print(line, file=sys.stderr)
    if not ranks.leave_together():
        print(f"{line} [MPI rank {ranks.rank()} stopped alone: ending the job]", file=sys.__stderr__, flush=True)
        ranks.abort(code)
    return code


if __name__ == "__main__":
    sys.exit(main())
