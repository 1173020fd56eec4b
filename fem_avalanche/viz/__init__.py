"""Pictures: the commands' matplotlib figures (``plots``), a run directory's front analysis and
pyvista renderings (``render``; ``fem_avalanche.render`` is its ``render``, left out here so as
not to hide the module), and the paper's Figs. 1-3 (``paper``: ``figure``)."""
from .paper import Figure, figure
from .render import FrontFrames, Rendering, analyze

__all__ = ["figure", "Figure", "analyze", "FrontFrames", "Rendering"]
