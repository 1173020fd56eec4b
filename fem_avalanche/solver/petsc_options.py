"""``solver.petsc_options``: PETSc's command-line form read into options under the prefix ``fa_``,
and each checked on a small system before a run starts (a value PETSc rejects, or an option this
solver never reads, is refused naming its key)."""
from __future__ import annotations

import ctypes

import numpy as np

from ..errors import InputError
from .assembly import Blocks
from .linalg import LinearSolveError

PREFIX = "fa_"
_CHECKED: set = set()  # option strings already checked in this process
DEFAULT_OPTIONS = {
    "ksp_type": "gmres", "ksp_gmres_restart": "30", "ksp_pc_side": "right", "ksp_norm_type": "unpreconditioned",
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "multiplicative",
    "fieldsplit_h_ksp_type": "preonly", "fieldsplit_h_pc_type": "hypre", "fieldsplit_h_pc_hypre_type": "boomeramg",
    "fieldsplit_A_ksp_type": "preonly", "fieldsplit_A_pc_type": "hypre", "fieldsplit_A_pc_hypre_type": "boomeramg",
}


def parse_options(text: str) -> dict:
    """``-key value -flag ...`` (PETSc's command-line form) as {key: value}; a flag's value is ""."""
    options, key = {}, None
    for token in text.split():
        if token.startswith("-") and not _number(token):
            key = token.lstrip("-")
            if not key:
                raise InputError(f"solver.petsc_options: {token!r} is not an option name")
            options[key] = ""
        elif key is None or options[key]:
            raise InputError(f"solver.petsc_options: the value {token!r} follows no option (write -name value)")
        else:
            options[key] = token
    return options


def _number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def checked_options(text: str) -> dict:
    """``parse_options(text)``, checked the first time this process sees ``text``."""
    options = parse_options(text)
    if text not in _CHECKED:
        check_options(options)
        _CHECKED.add(text)
    return options


def check_options(options: dict) -> None:
    """Refuse (InputError naming ``solver.petsc_options.KEY``) an option PETSc does not take: one
    whose value it rejects, or one that a solve of a small system of this kind never reads."""
    import scipy.sparse as sp

    from .petsc import PETScLinearSolver, petsc  # the solver these options are for
    PETSc = petsc()
    n = 8  # a 1D Laplacian per block, coupled: the smallest system with the run's structure
    K = sp.diags([-np.ones(n - 1), 2.5 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1], format="csr")
    C = sp.csr_matrix((0.1 * np.ones(K.nnz), K.indices, K.indptr), shape=K.shape)
    J = Blocks(K, C, C.copy(), K.copy())
    for key in list(options) + [None]:  # each alone (to name it), then all together
        trial = {key: options[key]} if key is not None else dict(options)
        name = f"solver.petsc_options.{key}" if key is not None else "solver.petsc_options"
        try:
            PETScLinearSolver(1e-8, 200, trial).solve(J, np.ones(2 * n))
            if key is not None and _unused(PETSc, PREFIX + key):
                raise InputError(f"{name}: not an option PETSc reads for this solver (the prefix {PREFIX} is"
                                 " added; PETSc's -help lists the KSP's and PC's options)")
        except (PETSc.Error, LinearSolveError) as exc:
            raise InputError(f"{name} = {trial.get(key, '')!r}: PETSc refuses it"
                             f" ({getattr(exc, 'ierr', exc)})") from None
        finally:
            opts = PETSc.Options()
            for k in {**DEFAULT_OPTIONS, **trial}:
                if opts.hasName(PREFIX + k):
                    opts.delValue(PREFIX + k)


def _unused(PETSc, name: str) -> bool:
    """Whether PETSc never read option ``name`` (PetscOptionsUsed, which petsc4py does not wrap;
    False where the library is not found)."""
    major, minor, _ = PETSc.Sys.getVersion()
    try:
        lib = ctypes.CDLL(f"libpetsc_real.so.{major}.{minor}")
    except OSError:
        return False
    used = ctypes.c_int(0)
    if lib.PetscOptionsUsed(None, name.encode(), ctypes.byref(used)) != 0:
        return False
    return not used.value
