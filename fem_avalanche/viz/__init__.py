"""Pictures: matplotlib figures (``plots``) and a run directory's analysis and pyvista
renderings (``render``)."""
