"""The optional dependencies, each behind an install extra: ``pip install "fem_avalanche[all]"``.

============  ==========  ====================================================
extra         package     needed for
============  ==========  ====================================================
``mesh``      gmsh        unstructured rectangles, chute meshes (``mesh``)
``viz``       pyvista     pictures of the fields (``render``)
``sweep``     dask        sweeps (``sweep``)
``verify``    sympy       the manufactured solution (``convergence``)
============  ==========  ====================================================
"""
from __future__ import annotations

import importlib

from .errors import InputError

EXTRAS = {"gmsh": "mesh", "pyvista": "viz", "dask.distributed": "sweep", "sympy": "verify"}


class MissingExtra(InputError):
    """An optional package that this call needs is not installed (exit 2: install it)."""


def require(module: str):
    """The optional ``module``, imported, or ``MissingExtra`` naming the extra that installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        extra = EXTRAS.get(module, "all")
        raise MissingExtra(f"this needs {module.split('.')[0]}, which is not installed:"
                           f' pip install "fem_avalanche[{extra}]"') from None
