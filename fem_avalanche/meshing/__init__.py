"""Meshes: ``Domain`` (a mesh with its periodic DOF map and boundary tags), rectangles and mesh files
(``domain``), gmsh chutes (``chutes``; ``mesh`` writes one), adaptive refinement (``adapt``:
``Adapter``), an adapted mesh split by its base cells (``forest``), the mass-conserving transfer
between meshes (``transfer``), point location (``locate``), triangle geometry (``geometry``), the
periodic map (``periodic``) and the node order (``meshtri``)."""
from .adapt import Adapter, AdaptError
from .chutes import mesh
from .domain import Domain, MeshError, from_settings, rectangle, refined
from .domain import load as load_mesh
from .transfer import Transfer

__all__ = ["Domain", "MeshError", "rectangle", "load_mesh", "refined", "from_settings", "mesh", "Adapter",
           "AdaptError", "Transfer"]
