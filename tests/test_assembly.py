"""The fast P1 kernels compute exactly the scikit-fem weak forms, and dF/du is F's derivative."""
import os

import numpy as np
import pytest

from fem_avalanche.meshing import domain as mesh
from fem_avalanche.solver import assembly, model, reference

from conftest import MESHES, random_state

PARAMS = model.Parameters(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0)

DOMAINS = {
    "structured periodic": lambda: mesh.rectangle(12, 6, 1.0, 0.75),
    "unstructured periodic": lambda: mesh.gmsh_rectangle(12, 6, 1.1),
    "walled strip (periodic x)": lambda: mesh.load(os.path.join(MESHES, "strip_walled.msh"), periodic="x"),
    "open chute": lambda: mesh.load(os.path.join(MESHES, "chute_small.msh")),
}


@pytest.fixture(params=list(DOMAINS), scope="module")
def domain(request):
    return DOMAINS[request.param]()


def varying_inclination(domain):
    """phi and delta0 that vary in x and y (a chute flattening downhill)."""
    from fem_avalanche.config import fields
    return fields.evaluate(dict(phi="0.5 - 0.2 * tanh((x - 6) / 2) + 0.05 * sin(y)",
                                delta0="1.16 - 0.3 / (1 + exp(-(x - 8)))"), domain.dof_coords)


@pytest.mark.parametrize("varying", [False, True], ids=["constant", "varying phi, delta0"])
def test_fast_assembly_equals_skfem_forms(domain, rng, varying):
    f = varying_inclination(domain) if varying else None
    S = assembly.P1System(domain, PARAMS, fields=f)
    u = random_state(S.n, rng)
    F, J = S.evaluate(u)
    F_ref, J_ref = reference.reference_evaluate(domain, PARAMS, u, fields=f)
    scale = np.abs(F_ref).max()
    assert np.abs(F - F_ref).max() <= 1e-12 * scale
    for name in ("hh", "hA", "Ah", "AA"):
        a, b = getattr(J, name), getattr(J_ref, name)
        assert abs(a - b).max() <= 1e-12 * max(abs(b).max(), 1e-300), name
    np.testing.assert_allclose(S.mass, reference.reference_mass(domain), rtol=1e-13)


@pytest.mark.parametrize("frame", [(0.0, 0.0, False), (1.7, 0.4, False), (0.0, 0.0, True)],
                         ids=["lab frame", "co-moving frame", "varying phi, delta0"])
def test_jacobian_matches_finite_differences(domain, rng, frame):
    """Central differences of F along random directions; error must shrink like eps^2. Also
    in a moving frame (F - V D_x u + eps K u, the soliton relaxation's operator)."""
    S = assembly.P1System(domain, PARAMS, frame_velocity=frame[0], frame_diffusion=frame[1],
                          fields=varying_inclination(domain) if frame[2] else None)
    u = random_state(S.n, rng, A_shift=0.05)  # keep A away from the kink of max(A, 0)
    _, J = S.evaluate(u)
    d = rng.standard_normal(2 * S.n)
    errs = []
    for eps in (1e-3, 1e-4):
        fd = (S.residual(u + eps * d) - S.residual(u - eps * d)) / (2 * eps)
        errs.append(np.abs(fd - J.matvec(d)).max() / np.abs(J.matvec(d)).max())
    assert errs[1] < 1e-6
    assert errs[1] < 0.05 * errs[0]  # second-order convergence of the difference quotient


def test_transport_rows_sum_to_zero_on_closed_domains(rng):
    """No flux leaves a periodic or walled domain: sum_i F_h,i = 0 for any state (exact mass)."""
    for make in (DOMAINS["structured periodic"], DOMAINS["walled strip (periodic x)"]):
        S = assembly.P1System(make(), PARAMS)
        F = S.residual(random_state(S.n, rng))
        assert abs(F[: S.n].sum()) < 1e-12 * np.abs(F[: S.n]).sum()


def test_outflow_removes_mass_at_the_advective_rate(rng):
    """On the open chute, -sum F_h = int_outflow alpha h^3 A+ n_x ds (midpoint rule), nothing else."""
    dom = DOMAINS["open chute"]()
    S = assembly.P1System(dom, PARAMS)
    h = np.full(S.n, 3.0)
    A = np.full(S.n, 0.5)
    F = S.residual(np.concatenate([h, A]))
    outflow_length = 10.0
    assert F[: S.n].sum() == pytest.approx(PARAMS.alpha * 27.0 * 0.5 * outflow_length, rel=1e-12)


@pytest.mark.parametrize("lumped", [False, True], ids=["default scheme", "lumped scheme"])
def test_fast_step_equals_the_plain_skfem_step(lumped):
    """A fluidized state, small: one backward-Euler step by the fast path (kernels, GMRES + AMG,
    inexact Newton with the predicted stop) equals the step computed the plain way (skfem.asm of
    the forms and of int u v every iteration, a direct solve, Newton to round-off), to 1e-8."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from skfem import BilinearForm, CellBasis, ElementTriP1, asm

    from fem_avalanche.config.settings import SchemeSettings, SolverOptions, TimeOptions
    from fem_avalanche.solver.assembly import P1System
    from fem_avalanche.solver.reference import reference_evaluate, reference_mass
    from fem_avalanche.solver.timestep import BDF2

    scheme = SchemeSettings.lumped() if lumped else SchemeSettings()

    dom = mesh.rectangle(200.0, 200.0, 200.0 / 40)
    params = model.Parameters(alpha=0.14, phi=0.5, delta0=1.16, beta=2.0)
    x, y = dom.dof_coords
    h = 2.285 + 3.0 * np.exp(-((x - 100.0) / 15.0) ** 2) * (1.0 + 0.05 * np.cos(2 * np.pi * y / 200.0))
    u0 = np.concatenate([h, np.exp(-((x - 100.0) / 20.0) ** 2)])
    dt = 0.1
    stepper = BDF2(P1System(dom, params, scheme), TimeOptions(dt_init=dt),
                   SolverOptions(linear="amg", newton_tol=1e-8, direct_max_dofs=1))
    fast, rep = stepper.solve_step(stepper.initial_state(u0), dt)
    assert rep.krylov > rep.newton  # GMRES really ran

    if lumped:
        M = sp.diags(np.concatenate([reference_mass(dom)] * 2))
    else:
        Mc = asm(BilinearForm(lambda u, v, w: u * v), CellBasis(dom.mesh, ElementTriP1(), intorder=2))
        M = sp.block_diag([dom.P.T @ Mc @ dom.P] * 2).tocsr()
    u = u0.copy()
    for _ in range(20):
        F, B = reference_evaluate(dom, params, u, scheme=scheme)
        R = M @ (u - u0) / dt + F
        du = spla.spsolve((B.full() + M / dt).tocsc(), -R)
        u += du
        if np.abs(du).max() < 1e-13 * np.abs(u).max():
            break
    assert np.abs(fast - u).max() <= 1e-8 * np.abs(u).max()


def test_small_and_large_meshes_assemble_the_same_on_one_thread_and_on_two():
    """The kernels run on one thread below parallel.SERIAL_BELOW elements, and on all of them above;
    either way F, dF/du and J x are bit for bit those of a one-thread run, and the caller's thread
    count is left as it was. In a subprocess with two numba threads (a test worker has one)."""
    import subprocess
    import sys

    code = """
import numba, numpy as np
from fem_avalanche.solver import assembly
from fem_avalanche import parallel
from fem_avalanche.meshing import domain as mesh
from fem_avalanche.solver import model
p = model.Parameters(alpha=0.14, phi=0.5, delta0=1.16, beta=-2.0)
for dx, varying in ((1.0, False), (0.2, False), (0.2, True)):  # 2304 and 57 600 elements: each side of the threshold
    dom = mesh.rectangle(48, 24, dx)
    x = dom.dof_coords[0]
    fields = dict(phi=0.5 + 0.1 * np.sin(x / 7), delta0=1.16 - 0.05 * np.cos(x / 5)) if varying else None
    S = assembly.P1System(dom, p, fields=fields)
    ne = S.t.shape[1]
    rng = np.random.default_rng(0)
    u = np.concatenate([2.0 + rng.random(S.n), rng.random(S.n) - 0.2])
    out = {}
    for threads in (1, 2):
        numba.set_num_threads(threads)
        F, B = S.evaluate(u)
        assert numba.get_num_threads() == threads
        # J x: scipy's four products, or on two threads (large mesh) the fused kernel, to the bit
        x = rng.normal(size=2 * S.n)
        y = B.matvec(x)
        n = S.n
        assert np.array_equal(y, np.concatenate([B.hh @ x[:n] + B.hA @ x[n:], B.Ah @ x[:n] + B.AA @ x[n:]]))
        out[threads] = np.concatenate([F, B.hh.data, B.hA.data, B.Ah.data, B.AA.data])
    assert np.array_equal(out[1], out[2]), (dx, varying)
    print(ne >= parallel.SERIAL_BELOW, parallel.parallel_rows(S.n))
"""
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # one mesh on each side of the threshold; the large one's J x took the threaded kernel
    assert proc.stdout.split() == ["False", "False", "True", "True", "True", "True"]


def test_threads_for_changes_only_the_calling_thread_and_restores_it():
    """numba's thread count is per calling thread: ``parallel.threads_for`` on one thread (a small
    mesh: one thread) leaves another thread's count as it is, and restores its own on the way out.
    In a subprocess with two numba threads (a test worker has one)."""
    import subprocess
    import sys

    code = """
import threading, numba
from fem_avalanche import parallel
seen = {}
inside, go = threading.Event(), threading.Event()
def small():
    with parallel.threads_for(10):
        seen["inside"] = numba.get_num_threads()
        inside.set(); go.wait()
    seen["after"] = numba.get_num_threads()
t = threading.Thread(target=small); t.start(); inside.wait()
seen["other"] = numba.get_num_threads(); go.set(); t.join()
print(seen["inside"], seen["other"], seen["after"])
"""
    env = dict(os.environ, NUMBA_NUM_THREADS="2")
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["1", "2", "2"]
