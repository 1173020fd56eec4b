"""One implicit step beside dolfinx's: CPU seconds to the same residual, one thread each.

    python benchmarks/peers.py [--nodes 200000 800000] [--repeat 2] [--rtol 2e-12]
                               [--peers ../shared/peers] [--only project|dolfinx] [--json OUT]

The step is the peers' benchmark (``../shared/peers``, its README): one backward-Euler step of
dt = 0.1 on the fluidized periodic 200 x 200 square of n x n cells, Newton from the old state.
This project's step (benchmarks/step.py's ``fluidized``: GMRES + the block Gauss-Seidel AMG
preconditioner of ``solver/linalg.py``, the serial path) runs in this process; dolfinx 0.5.2
(``dolfinx_bench.py``: PETSc GMRES + fieldsplit multiplicative BoomerAMG, dolfinx_mpc for the
periodicity) in a child of the system interpreter, with the peers' Newton stop moved from
1e-8 to ``--rtol`` (||R_k|| < rtol ||R_0||). The two alternate ``--repeat`` times; the best CPU
time of each is kept. CPU seconds are the step's own: ours ``time.process_time`` around
``solve_step``, dolfinx's the sum over its Newton iterations (residual, Jacobian, PC set-up,
Krylov, update) that its script reports; neither counts the mesh, the forms' compilation or the
matrices' allocation. ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS`` and ``NUMBA_NUM_THREADS``
are 1 for both.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ONE_THREAD = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS", "MKL_NUM_THREADS")}
os.environ.update(ONE_THREAD)  # before numpy and numba are imported

import numpy as np  # noqa: E402

sys.path.insert(0, HERE)
import step  # noqa: E402  (benchmarks/step.py: the same state and step)

import fem_avalanche as fa  # noqa: E402

PEERS = os.path.normpath(os.path.join(HERE, "..", "..", "shared", "peers"))
# the peers' script with its Newton stop (common.NEWTON_RTOL, read at its import) replaced
RUNNER = ("import runpy, sys; sys.path.insert(0, {peers!r}); import common; common.NEWTON_RTOL = {rtol!r}; "
          "sys.argv = ['dolfinx_bench.py'] + {argv!r}; "
          "runpy.run_path({script!r}, run_name='__main__')")


def ours(n: int) -> dict:
    """This project's step on the square of about n nodes: CPU seconds, counts, final residual."""
    dom, _, stepper, u0 = step.fluidized(n, fa.SolverOptions(linear="amg", newton_tol=1e-6))
    state = stepper.initial_state(u0)
    a0, hist = stepper.history(state, 0.1)
    r0 = float(np.linalg.norm(stepper.residual(u0, hist, a0, 0.1, jacobian=False)[0]))
    cpu, wall = time.process_time(), time.perf_counter()
    u, rep = stepper.solve_step(state, 0.1)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    r = float(np.linalg.norm(stepper.residual(u, hist, a0, 0.1, jacobian=False)[0]))
    return dict(nodes=dom.ndof, cpu=cpu, wall=wall, newton=rep.newton, krylov=rep.krylov, relres=r / r0)


def dolfinx(n: int, rtol: float, peers: str, python: str) -> dict:
    """dolfinx_bench.py on n x n cells in a child process: the same quantities, from its JSON."""
    cells = int(round(n ** 0.5))
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "dolfinx.json")
        code = RUNNER.format(peers=peers, rtol=rtol, argv=["--n", str(cells), "--json", out],
                             script=os.path.join(peers, "dolfinx_bench.py"))
        done = subprocess.run([python, "-c", code], env=dict(os.environ, **ONE_THREAD), cwd=tmp,
                              capture_output=True, text=True)
        if done.returncode != 0 or not os.path.exists(out):
            tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
            raise SystemExit(f"dolfinx_bench.py --n {cells} failed (exit {done.returncode}): {tail[0]}")
        with open(out) as fh:
            res = json.load(fh)
    its = res["iters"]
    return dict(nodes=res["nodes"], cpu=sum(it["c_iter"] for it in its), wall=res["t_step"],
                newton=res["newton_its"], krylov=sum(it["lin_its"] for it in its), relres=res["final_relres"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, nargs="+", default=[200_000, 800_000])
    ap.add_argument("--repeat", type=int, default=2, help="alternated runs of each; the best is kept")
    ap.add_argument("--rtol", type=float, default=2e-12,
                    help="dolfinx's Newton stop ||R|| < rtol ||R_0|| (ours: its own default rule; both reported)")
    ap.add_argument("--peers", default=PEERS, help="the peers' folder (dolfinx_bench.py, common.py)")
    ap.add_argument("--python", default="/usr/bin/python3", help="the interpreter that has dolfinx")
    ap.add_argument("--only", choices=("project", "dolfinx"), help="run one side only (no ratio)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    if args.only != "project" and not os.path.isfile(os.path.join(args.peers, "dolfinx_bench.py")):
        ap.error(f"--peers {args.peers}: no dolfinx_bench.py there")
    if args.repeat < 1 or any(n < 100 or n > 4_000_000 for n in args.nodes):
        ap.error("--repeat must be >= 1 and --nodes within 100..4000000")
    rows = []
    print(f"{'code':>8} {'nodes':>8} {'CPU s':>7} {'wall s':>7} {'newton':>6} {'krylov':>6} {'rel.res':>8}", flush=True)
    for n in args.nodes:
        best: dict = {}
        for _ in range(args.repeat):
            for name, run in (("project", lambda: ours(n)),
                              ("dolfinx", lambda: dolfinx(n, args.rtol, args.peers, args.python))):
                if args.only not in (None, name):
                    continue
                r = run()
                print(f"{name:>8} {r['nodes']:>8} {r['cpu']:>7.2f} {r['wall']:>7.2f} {r['newton']:>6}"
                      f" {r['krylov']:>6} {r['relres']:>8.1e}", flush=True)
                if name not in best or r["cpu"] < best[name]["cpu"]:
                    best[name] = dict(r, code=name)
        if len(best) == 2:
            ratio = best["dolfinx"]["cpu"] / best["project"]["cpu"]
            print(f"best of {args.repeat} at {best['project']['nodes']} nodes: dolfinx / project CPU = {ratio:.2f}",
                  flush=True)
        rows += list(best.values())
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
