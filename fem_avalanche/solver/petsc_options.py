"""``solver.petsc_options``: PETSc's command-line form read into options under the prefix ``fa_``,
and whether PETSc read an option (the solver's ``check_options`` refuses one it never reads)."""
from __future__ import annotations

import ctypes
import functools

from ..errors import InputError

PREFIX = "fa_"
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


@functools.cache
def library(PETSc):
    """PETSc's shared library (ctypes), for the few functions petsc4py does not wrap; None if not found."""
    major, minor, _ = PETSc.Sys.getVersion()
    try:
        return ctypes.CDLL(f"libpetsc_real.so.{major}.{minor}")
    except OSError:
        return None


def unused(PETSc, name: str) -> bool:
    """Whether PETSc never read option ``name`` (PetscOptionsUsed; False where the library is not found)."""
    lib = library(PETSc)
    used = ctypes.c_int(0)
    if lib is None or lib.PetscOptionsUsed(None, name.encode(), ctypes.byref(used)) != 0:
        return False
    return not used.value
