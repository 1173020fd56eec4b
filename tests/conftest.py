import os

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One test per core (pytest -n 2): each on one thread, as the members of a sweep are, so that
    # two workers do not wait for each other's threads (the variables reach subprocesses too).
    for var in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402  (after the thread settings, which numpy and numba read at import)
import pytest  # noqa: E402

from fem_avalanche.config import loader as config  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MESHES = os.path.join(ROOT, "meshes")
EXAMPLES = os.path.join(ROOT, "examples")


def small_config(**sections):
    """Defaults plus overrides: small_config(mesh=dict(Lx=40), time=dict(t_end=5))."""
    return config.defaults().updated(**sections)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def random_state(n, rng, A_shift=-0.2):
    """A state with h > 0 and A of both signs (so the max(A, 0) branches are exercised)."""
    return np.concatenate([2.0 + rng.random(n), rng.random(n) + A_shift])
