import os

import numpy as np
import pytest

from fem_avalanche import config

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
