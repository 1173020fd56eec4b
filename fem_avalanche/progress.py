"""Progress: one channel, the ``fem_avalanche`` logger, one structured event per stage.

Every long computation calls ``report(event, message, **data)``: an INFO record on the
``fem_avalanche`` logger whose ``event`` attribute names what moved on and whose ``data`` holds
its numbers:

========== =========================================================== ==========================
event      when                                                        data
========== =========================================================== ==========================
run        a 2D run begins (its mesh)                                  out_dir, restart
step       a 2D run accepted a step                                    row (diagnostics), t_end
adapt      a 2D run made a new mesh                                    row (adaptations.csv)
sample     a growth-rate measurement took a sample                     t, amplitude
soliton    a stage of a soliton's route, continuation or resolution    (the message)
stability  a share of a dispersion curve's wavenumbers is done         done, total, q, lam
scan       one alpha of a scan                                         row (or stopped)
level      one level of a convergence study                            row
member     a sweep's member ended                                      done, running, failed, total, eta
========== =========================================================== ==========================

Progress is shown once a handler is attached: ``show_progress()`` prints the messages (a
script's one call); the command line attaches its own progress line. Warnings (``warn``: a
resolution that was not reached) are shown in any case.
"""
from __future__ import annotations

import logging
import sys

from . import ranks

LOGGER = logging.getLogger("fem_avalanche")


def report(event: str, message: str, **data) -> None:
    """One progress event (see the module's table)."""
    if LOGGER.isEnabledFor(logging.INFO) and ranks.is_root():
        LOGGER.info(message, extra={"event": event, "data": data})


def warn(event: str, message: str, **data) -> None:
    """A result that is less than asked for (a resolution not reached): a WARNING record, shown on
    stderr even where no handler is attached (Python's last-resort handler)."""
    if ranks.is_root():
        LOGGER.warning(message, extra={"event": event, "data": data})


def duration(seconds: float) -> str:
    """45s, 12m05s, 3h07m."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def show_progress(stream=None, events: tuple[str, ...] | None = None) -> logging.Handler:
    """Print every progress message (or only those of ``events``) on ``stream`` (stderr).
    Returns the handler: ``logging.getLogger("fem_avalanche").removeHandler(h)`` stops it.

    Parameters
    ----------
    stream : file, optional
        Where to print (default: sys.stderr).
    events : tuple of str, optional
        Only these events (``step``, ``adapt``, ``soliton``, ...; the table in ``progress``); default all.

    Returns
    -------
    logging.Handler
        The handler attached to the ``fem_avalanche`` logger.
    """
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    if events is not None:
        handler.addFilter(lambda record: getattr(record, "event", None) in events)
    LOGGER.addHandler(handler)
    LOGGER.setLevel(logging.INFO)
    return handler
