"""The 2D solver: pointwise coefficients and weak forms (``model``), their fast P1 assembly
(``assembly``, ``kernels``), AMG-preconditioned Krylov solves (``linalg``) and variable-step BDF2
with Newton (``timestep``)."""
