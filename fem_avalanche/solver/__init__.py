"""The 2D solver: pointwise coefficients and weak forms (``model``), their fast P1 assembly with
the scheme's rules (``assembly``: ``P1System``; ``kernels``) and the plain scikit-fem assembly
it is tested against (``reference``), direct and AMG-preconditioned Krylov
solves (``linalg``), the PETSc path (``petsc``, ``petsc_options``, ``backend``), the distributed
mesh (``distributed``: ``distribute``, ``LocalDomain``), its adaptive pieces (``adapted``:
each rank's base cells refined) and the reductions over a vector's owned
entries (``owned``), and variable-step BDF2 with Newton (``timestep``: ``BDF2``, ``State``)."""
from .assembly import P1System
from .distributed import LocalDomain, distribute
from .linalg import LinearSolver
from .model import weak_forms
from .timestep import BDF2, State, StepReport, TimeStepError

__all__ = ["P1System", "BDF2", "State", "StepReport", "TimeStepError", "LinearSolver", "weak_forms", "distribute",
           "LocalDomain"]
