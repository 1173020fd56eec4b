import hashlib
import os
import shutil

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One test per core (pytest -n 2): each on one thread, as the members of a sweep are, so that
    # two workers do not wait for each other's threads (the variables reach subprocesses too).
    for var in ("NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(var, "1")

import numpy as np  # noqa: E402  (after the thread settings, which numpy and numba read at import)
import pytest  # noqa: E402

from fem_avalanche import cli  # noqa: E402
from fem_avalanche.config import loader as config  # noqa: E402
from fem_avalanche.files import LOCK  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MESHES = os.path.join(ROOT, "meshes")
EXAMPLES = os.path.join(ROOT, "examples")

# a tiny quick start, and the command line as a function (the run-directory tests)
QUICK = os.path.join(EXAMPLES, "quickstart.toml")
TINY = ["--set", "mesh.Lx=20.0", "--set", "mesh.Ly=2.0", "--set", "mesh.dx=1.0", "--set", "time.t_end=1.0",
        "--set", "output.interval=0.5", "--set", "initial.x_center=5.0", "--set", "initial.width=6.0"]


def call(argv):
    try:
        return cli.main(argv)
    except SystemExit as exc:  # argparse
        return exc.code


def snapshot(d):
    return {n: hashlib.sha256(open(os.path.join(d, n), "rb").read()).hexdigest()
            for n in sorted(os.listdir(d)) if os.path.isfile(os.path.join(d, n)) and n != LOCK}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("runs") / "R")
    assert cli.main(["run", QUICK, "--out", out] + TINY) == 0
    return out


@pytest.fixture
def run_copy(finished_run, tmp_path):
    out = str(tmp_path / "R")
    shutil.copytree(finished_run, out)
    return out


def small_config(**sections):
    """Defaults plus overrides: small_config(mesh=dict(Lx=40), time=dict(t_end=5))."""
    return config.defaults().updated(**sections)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


def random_state(n, rng, A_shift=-0.2):
    """A state with h > 0 and A of both signs (so the max(A, 0) branches are exercised)."""
    return np.concatenate([2.0 + rng.random(n), rng.random(n) + A_shift])
