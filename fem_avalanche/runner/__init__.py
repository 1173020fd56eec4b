"""A 2D run: ``Simulation`` (config -> mesh -> model -> stepper), its files (``output``) and the
front analysis it records (``analysis``)."""
