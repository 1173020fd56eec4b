"""Make tests/data/v1_runs: two half-done run directories written by the code of commit 9f6d9da,
whose checkpoints carry no format version (version 1). tests/test_checkpoint.py continues them
with today's code and checks that the continued runs equal runs made in one go.

* ``fixed``: a periodic strip, direct solves, stopped at an output time (t = 1.5 of 3);
* ``adaptive``: an adaptive strip with AMG, stopped between output times by a SIGTERM-like stop,
  so that its checkpoint holds the kept preconditioners and the adaptive mesh's counters.

Run from a checkout of 9f6d9da (``git worktree add /tmp/v1 9f6d9da``), from the repository's
top: ``PYTHONPATH=/tmp/v1 python tests/data/make_v1_runs.py``. Not run by the tests.
"""
import os
import shutil

from fem_avalanche.config import loader
from fem_avalanche.errors import request_stop
from fem_avalanche.runner.simulation import RunError, Simulation
from fem_avalanche.solver.timestep import BDF2

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "v1_runs")

FIXED = dict(mesh=dict(Lx=30.0, Ly=3.0, dx=1.0), initial=dict(x_center=8.0, width=6.0, noise=0.02),
             output=dict(interval=1.5), time=dict(t_end=3.0, rtol=1e-2, atol=1e-2), solver=dict(linear="direct"))
ADAPTIVE = dict(mesh=dict(Lx=40.0, Ly=6.0), initial=dict(x_center=12.0, width=8.0, noise=0.01, seed=2),
                time=dict(t_end=4.0, rtol=1e-2, atol=1e-2), output=dict(interval=2.0),
                adapt=dict(enabled=True, dx_min=0.5, dx_max=2.0, buffer=3.0, interval=3),
                solver=dict(linear="amg", amg_reuse_steps=8))
STOP_AT_CALL = 15  # the adaptive run's stop: after this many step attempts (between its outputs)


def config(sections):
    return loader.defaults().updated(**sections)


def main():
    shutil.rmtree(HERE, ignore_errors=True)
    os.makedirs(HERE)
    Simulation(config(FIXED).updated(time=dict(t_end=1.5))).run(os.path.join(HERE, "fixed"))
    step, calls = BDF2.step, []

    def stepping(self, state, dt):
        calls.append(1)
        if len(calls) == STOP_AT_CALL:
            request_stop("SIGTERM")
        return step(self, state, dt)
    BDF2.step = stepping
    try:
        Simulation(config(ADAPTIVE)).run(os.path.join(HERE, "adaptive"))
    except RunError as exc:
        print("stopped as meant:", exc)
    else:
        raise SystemExit("the adaptive run was meant to stop")
    finally:
        BDF2.step = step


if __name__ == "__main__":
    main()
