"""Threads: numba's kernels and scipy's k-d tree queries share one bound (NUMBA_NUM_THREADS).

numba's thread count is per calling thread (``numba.set_num_threads`` is thread-local), so
``threads_for`` changes it only for the caller's own thread, and restores it on the way out.
"""
from __future__ import annotations

from contextlib import contextmanager

import numba

# Below this many elements the kernels run on one thread: a threaded region then saves a fraction
# of a millisecond and, on a machine whose other core is busy (an ensemble, a second run, a
# parallel test suite), waits for it, several times the serial time (docs/performance.md).
SERIAL_BELOW = 20_000


@contextmanager
def threads_for(ne: int):
    """Run the kernels inside on one thread if the mesh has fewer than SERIAL_BELOW elements."""
    before = numba.get_num_threads()
    if ne >= SERIAL_BELOW or before == 1:
        yield
        return
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def parallel_rows(n: int) -> bool:
    """Whether a loop over n rows or elements runs threaded (``threads_for``'s rule)."""
    return n >= SERIAL_BELOW and numba.get_num_threads() > 1


def workers() -> int:
    """Threads for scipy's k-d tree queries (``cKDTree.query(workers=...)``): as many as numba's
    (NUMBA_NUM_THREADS, docs/performance.md), so that one setting bounds a run's threads."""
    return numba.get_num_threads()
